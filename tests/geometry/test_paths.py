"""Muscle paths on tiny models built in code: closed forms and a second method.

The models are written as small OpenSim 4 .osim files (the builder functions
below are reused by the OpenSim comparisons in test_paths_opensim.py and
test_osim.py) and loaded with :func:`bonemech.io.osim.read_osim`.

Checks:
- a one-segment muscle over a pin joint: law of cosines length and its
  derivative as moment arm (r = -dL/dq), lengthening speed -r qdot;
- a ConditionalPathPoint is in the path exactly while its coordinate lies in
  its range, ends included;
- MovingPathPoints and a CoordinateCouplerConstraint: moment arms equal a
  central finite difference of our own lengths, with the coupled coordinate
  moved together with its independent one;
- a batch over frames equals a loop over single frames;
- the force lines with the per-coordinate twists reproduce the moment arms by
  virtual power, and a muscle's pulls on all bodies sum to zero.
"""

from __future__ import annotations

import numpy as np
import pytest

from bonemech.errors import DataError
from bonemech.geometry.kinematics import forward_kinematics
from bonemech.geometry.paths import muscle_force_lines, muscle_geometry
from bonemech.io.osim import read_osim

# --------------------------------------------------------------------------
# builder of small OpenSim 4 models
# --------------------------------------------------------------------------


def _v(x) -> str:
    return " ".join(repr(float(a)) for a in x)


def body_xml(name, mass=1.0, com=(0, 0, 0), inertia=(0.01, 0.01, 0.01, 0, 0, 0)) -> str:
    return (
        f'<Body name="{name}"><mass>{float(mass)!r}</mass><mass_center>{_v(com)}</mass_center>'
        f"<inertia>{_v(inertia)}</inertia></Body>"
    )


def coordinate_xml(name, rng=(-3.0, 3.0), default=0.0, locked=False) -> str:
    return (
        f'<Coordinate name="{name}"><default_value>{float(default)!r}</default_value>'
        f"<range>{_v(rng)}</range><clamped>false</clamped><locked>{'true' if locked else 'false'}</locked></Coordinate>"
    )


def _offset(name, parent, t, o) -> str:
    return (
        f'<PhysicalOffsetFrame name="{name}"><socket_parent>{parent}</socket_parent>'
        f"<translation>{_v(t)}</translation><orientation>{_v(o)}</orientation></PhysicalOffsetFrame>"
    )


def joint_xml(kind, name, parent, child, coords, parent_t=(0, 0, 0), parent_o=(0, 0, 0),
              child_t=(0, 0, 0), child_o=(0, 0, 0), extra="") -> str:
    """A joint with offset frames on both sides; ``parent``/``child`` are frame
    paths (``/ground``, ``/bodyset/a``); ``coords`` a list of coordinate XML strings."""
    pname, cname = f"{name}_parent_offset", f"{name}_child_offset"
    return (
        f'<{kind} name="{name}"><socket_parent_frame>{pname}</socket_parent_frame>'
        f"<socket_child_frame>{cname}</socket_child_frame>"
        f"<coordinates>{''.join(coords)}</coordinates>{extra}"
        f"<frames>{_offset(pname, parent, parent_t, parent_o)}{_offset(cname, child, child_t, child_o)}</frames>"
        f"</{kind}>"
    )


def pin_xml(name, parent, child, coord, **kw) -> str:
    rng = kw.pop("rng", (-3.0, 3.0))
    return joint_xml("PinJoint", name, parent, child, [coordinate_xml(coord, rng)], **kw)


def point_xml(name, frame, loc) -> str:
    return f'<PathPoint name="{name}"><socket_parent_frame>{frame}</socket_parent_frame><location>{_v(loc)}</location></PathPoint>'


def conditional_xml(name, frame, loc, coord_path, lo, hi) -> str:
    return (
        f'<ConditionalPathPoint name="{name}"><socket_parent_frame>{frame}</socket_parent_frame>'
        f"<location>{_v(loc)}</location><socket_coordinate>{coord_path}</socket_coordinate>"
        f"<range>{float(lo)!r} {float(hi)!r}</range></ConditionalPathPoint>"
    )


def spline_xml(x, y) -> str:
    return f'<SimmSpline name="function"><x>{_v(x)}</x><y>{_v(y)}</y></SimmSpline>'


def constant_xml(c) -> str:
    return f'<Constant name="function"><value>{float(c)!r}</value></Constant>'


def moving_xml(name, frame, funcs, coord_paths) -> str:
    """A MovingPathPoint: ``funcs`` three function XML strings, ``coord_paths`` three coordinate paths."""
    parts = [f'<MovingPathPoint name="{name}"><socket_parent_frame>{frame}</socket_parent_frame>']
    for ax, cp in zip("xyz", coord_paths):
        parts.append(f"<socket_{ax}_coordinate>{cp}</socket_{ax}_coordinate>")
    for ax, fn in zip("xyz", funcs):
        parts.append(f"<{ax}_location>{fn}</{ax}_location>")
    parts.append("</MovingPathPoint>")
    return "".join(parts)


def muscle_xml(name, points, cls="Thelen2003Muscle", fmax=1000.0, lopt=0.1, lts=0.2, penn=0.0, wraps="") -> str:
    return (
        f'<{cls} name="{name}"><GeometryPath name="geometrypath"><PathPointSet><objects>{"".join(points)}'
        f"</objects></PathPointSet>{wraps}</GeometryPath>"
        f"<max_isometric_force>{float(fmax)!r}</max_isometric_force>"
        f"<optimal_fiber_length>{float(lopt)!r}</optimal_fiber_length>"
        f"<tendon_slack_length>{float(lts)!r}</tendon_slack_length>"
        f"<pennation_angle_at_optimal>{float(penn)!r}</pennation_angle_at_optimal></{cls}>"
    )


def coupler_xml(name, independent, dependent, function) -> str:
    return (
        f'<CoordinateCouplerConstraint name="{name}"><isEnforced>true</isEnforced>'
        f"<coupled_coordinates_function>{function}</coupled_coordinates_function>"
        f"<independent_coordinate_names>{independent}</independent_coordinate_names>"
        f"<dependent_coordinate_name>{dependent}</dependent_coordinate_name>"
        f"<scale_factor>1</scale_factor></CoordinateCouplerConstraint>"
    )


def model_xml(name, bodies, joints, muscles=(), constraints=(), gravity=(0, -9.80665, 0)) -> str:
    cons = f"<ConstraintSet><objects>{''.join(constraints)}</objects></ConstraintSet>" if constraints else ""
    return (
        '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">\n'
        f'<Model name="{name}">\n<Ground name="ground" />\n<gravity>{_v(gravity)}</gravity>\n'
        f"<BodySet><objects>\n{chr(10).join(bodies)}\n</objects></BodySet>\n"
        f"<JointSet><objects>\n{chr(10).join(joints)}\n</objects></JointSet>\n{cons}\n"
        f"<ForceSet><objects>\n{chr(10).join(muscles)}\n</objects></ForceSet>\n"
        "</Model>\n</OpenSimDocument>\n"
    )


def write_model(tmp_path, name, text):
    p = tmp_path / f"{name}.osim"
    p.write_text(text)
    return p


# --------------------------------------------------------------------------
# the tiny models
# --------------------------------------------------------------------------

JOINT_CENTRE = np.array([0.1, 0.5, -0.05])
RA, ALPHA, ZA = 0.3, 0.4, 0.02  # origin in ground: joint centre + polar (RA, ALPHA) + z offset
RB, BETA, ZB = 0.2, -2.0, -0.03  # insertion in the link: polar (RB, BETA) + z offset


def _polar(r, a, z):
    return np.array([r * np.cos(a), r * np.sin(a), z])


def pin_model_text() -> str:
    """Ground -> link by a pin about z at JOINT_CENTRE; one muscle ground -> link."""
    a = JOINT_CENTRE + _polar(RA, ALPHA, ZA)
    b = _polar(RB, BETA, ZB)
    return model_xml(
        "pin",
        [body_xml("link", 2.0, (0, -0.2, 0))],
        [pin_xml("pin", "/ground", "/bodyset/link", "q", parent_t=JOINT_CENTRE)],
        [muscle_xml("m", [point_xml("o", "/ground", a), point_xml("i", "/bodyset/link", b)])],
    )


COND_RANGE = (-0.8, 0.3)
VIA = np.array([0.12, 0.15, 0.0])


def conditional_model_text() -> str:
    """The pin model with a ConditionalPathPoint on the link between origin and insertion."""
    a = JOINT_CENTRE + _polar(RA, ALPHA, ZA)
    b = _polar(RB, BETA, ZB)
    return model_xml(
        "conditional",
        [body_xml("link", 2.0, (0, -0.2, 0))],
        [pin_xml("pin", "/ground", "/bodyset/link", "q", parent_t=JOINT_CENTRE)],
        [
            muscle_xml(
                "m",
                [
                    point_xml("o", "/ground", a),
                    conditional_xml("via", "/bodyset/link", VIA, "/jointset/pin/q", *COND_RANGE),
                    point_xml("i", "/bodyset/link", b),
                ],
            )
        ],
    )


KNOTS = np.linspace(-2.0, 2.0, 9)


def chain_model_text(coupled: bool = False, mixed_moving: bool = True) -> str:
    """Ground -pin q1-> a -pin q2-> b (second pin tilted), muscles with moving and
    conditional points; with ``coupled`` q2 = poly(q1) by a CoordinateCouplerConstraint.
    With ``mixed_moving`` the z location of m_moving's insertion is driven by q1 while x
    and y follow q2 (OpenSim 4.6 refuses that: all three must follow one coordinate)."""
    fx = spline_xml(KNOTS, 0.05 + 0.02 * np.sin(KNOTS))
    fy = spline_xml(KNOTS, -0.1 + 0.03 * KNOTS**2 / 4)
    fz = spline_xml(KNOTS, 0.01 * KNOTS)
    bodies = [
        body_xml("a", 3.0, (0.0, -0.2, 0.01), (0.05, 0.01, 0.05, 0.001, 0, 0)),
        body_xml("b", 1.5, (0.02, -0.15, 0.0), (0.02, 0.005, 0.02, 0, 0.001, 0)),
    ]
    joints = [
        pin_xml("j1", "/ground", "/bodyset/a", "q1", parent_t=(0, 1.0, 0), parent_o=(0.1, 0.2, 0.0)),
        pin_xml("j2", "/bodyset/a", "/bodyset/b", "q2", parent_t=(0.01, -0.4, 0.0), parent_o=(0.3, 0.0, 0.2),
                child_t=(0.0, 0.02, 0.01), child_o=(0.0, 0.0, 0.1), rng=(-2.5, 2.5)),
    ]
    muscles = [
        # ground -> b over both joints, with a moving insertion driven by q2 (x, y) and q1 (z)
        muscle_xml("m_moving", [
            point_xml("o", "/ground", (0.05, 1.1, 0.02)),
            point_xml("v", "/bodyset/a", (0.04, -0.35, 0.01)),
            moving_xml("i", "/bodyset/b", (fx, fy, fz), ("/jointset/j2/q2", "/jointset/j2/q2", "/jointset/j1/q1" if mixed_moving else "/jointset/j2/q2")),
        ]),
        # a moving point on body a driven by q2, a coordinate that does not move a
        muscle_xml("m_moving_a", [
            moving_xml("o", "/bodyset/a", (fx, fy, constant_xml(0.03)), ("/jointset/j2/q2",) * 3),
            point_xml("i", "/bodyset/b", (-0.03, -0.1, 0.0)),
        ]),
        # a conditional via point on a, driven by q2
        muscle_xml("m_cond", [
            point_xml("o", "/ground", (-0.05, 0.95, -0.02)),
            conditional_xml("v", "/bodyset/a", (-0.05, -0.38, 0.0), "/jointset/j2/q2", -1.0, 0.5),
            point_xml("i", "/bodyset/b", (-0.02, -0.05, 0.01)),
        ]),
        # a plain two-joint muscle with a via point on the middle body
        muscle_xml("m_plain", [
            point_xml("o", "/ground", (0.0, 1.05, 0.04)),
            point_xml("v1", "/bodyset/a", (0.03, -0.1, 0.03)),
            point_xml("v2", "/bodyset/a", (0.03, -0.3, 0.03)),
            point_xml("i", "/bodyset/b", (0.02, -0.2, 0.02)),
        ]),
    ]
    cons = []
    if coupled:
        cons = [coupler_xml("c", "q1", "q2", '<PolynomialFunction name="function"><coefficients>0.3 0.8 0.1</coefficients></PolynomialFunction>')]
    return model_xml("coupled" if coupled else "chain", bodies, joints, muscles, cons)


def coupler_value(q1):
    """q2 = 0.3 q1^2 + 0.8 q1 + 0.1 (OpenSim's PolynomialFunction: highest power first)."""
    return 0.3 * q1**2 + 0.8 * q1 + 0.1


@pytest.fixture(scope="module")
def pin_model(tmp_path_factory):
    return read_osim(write_model(tmp_path_factory.mktemp("pin"), "pin", pin_model_text()))


@pytest.fixture(scope="module")
def conditional_model(tmp_path_factory):
    return read_osim(write_model(tmp_path_factory.mktemp("cond"), "conditional", conditional_model_text()))


@pytest.fixture(scope="module")
def chain_model(tmp_path_factory):
    return read_osim(write_model(tmp_path_factory.mktemp("chain"), "chain", chain_model_text()))


@pytest.fixture(scope="module")
def coupled_model(tmp_path_factory):
    return read_osim(write_model(tmp_path_factory.mktemp("coupled"), "coupled", chain_model_text(coupled=True)))


def _rz(q):
    c, s = np.cos(q), np.sin(q)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# --------------------------------------------------------------------------
# closed forms
# --------------------------------------------------------------------------


def test_pin_joint_one_segment_law_of_cosines(pin_model):
    q = np.linspace(-2.9, 2.9, 59)
    geo = muscle_geometry(pin_model, q[:, None])
    theta = BETA + q - ALPHA  # angle between origin and insertion seen from the joint axis
    L = np.sqrt(RA**2 + RB**2 - 2 * RA * RB * np.cos(theta) + (ZA - ZB) ** 2)
    r = -RA * RB * np.sin(theta) / L  # -dL/dq
    np.testing.assert_allclose(geo.length[:, 0], L, rtol=0, atol=1e-12)
    np.testing.assert_allclose(geo.moment_arms[:, 0, 0], r, rtol=0, atol=1e-12)
    assert geo.length.shape == (59, 1) and geo.moment_arms.shape == (59, 1, 1)


def test_pin_joint_lengthening_speed_is_minus_moment_arm_times_speed(pin_model):
    q = np.linspace(-2.0, 2.0, 21)[:, None]
    qdot = np.linspace(-3.0, 5.0, 21)[:, None]
    geo = muscle_geometry(pin_model, q, qdot)
    theta = BETA + q[:, 0] - ALPHA
    L = np.sqrt(RA**2 + RB**2 - 2 * RA * RB * np.cos(theta) + (ZA - ZB) ** 2)
    dLdt = RA * RB * np.sin(theta) / L * qdot[:, 0]
    np.testing.assert_allclose(geo.speed[:, 0], dLdt, rtol=0, atol=1e-12)


def _conditional_lengths(q):
    a = JOINT_CENTRE + _polar(RA, ALPHA, ZA)
    b = _polar(RB, BETA, ZB)
    out_with, out_without = [], []
    for x in q:
        R = _rz(x)
        pv = JOINT_CENTRE + R @ VIA
        pb = JOINT_CENTRE + R @ b
        out_with.append(np.linalg.norm(pv - a) + np.linalg.norm(pb - pv))
        out_without.append(np.linalg.norm(pb - a))
    return np.array(out_with), np.array(out_without)


# OpenSim's ConditionalPathPoint::isActive (ConditionalPathPoint.cpp, 4.x):
#     value >= get_range(0) - 1e-5 && value <= get_range(1) + 1e-5
COND_TOL = 1e-5


def test_conditional_point_switches_in_and_out_at_its_range_ends(conditional_model):
    """Active exactly while lo - 1e-5 <= q <= hi + 1e-5, as OpenSim decides it
    (test_paths_opensim.py checks the same poses against OpenSim itself)."""
    lo, hi = COND_RANGE
    out, inn = 2 * COND_TOL, 0.5 * COND_TOL
    q = np.array([lo - 0.5, lo - out, lo - inn, lo, lo + inn, 0.5 * (lo + hi), hi - inn, hi, hi + inn, hi + out, hi + 0.5])
    active = np.array([False, False, True, True, True, True, True, True, True, False, False])
    geo = muscle_geometry(conditional_model, q[:, None])
    with_via, without = _conditional_lengths(q)
    expected = np.where(active, with_via, without)
    # the via point is off the straight line, so the two lengths differ clearly
    assert np.all(np.abs(with_via - without) > 1e-3)
    np.testing.assert_allclose(geo.length[:, 0], expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(geo.points.active[:, 1], active)


def test_conditional_point_moment_arm_follows_the_active_path(conditional_model):
    lo, hi = COND_RANGE
    h = 1e-6
    q = np.array([lo - 0.4, lo + 0.1, 0.0, hi - 0.1, hi + 0.4])
    geo = muscle_geometry(conditional_model, q[:, None])
    wp, np_ = _conditional_lengths(q + h)
    wm, nm = _conditional_lengths(q - h)
    inside = (q >= lo) & (q <= hi)
    fd = -np.where(inside, wp - wm, np_ - nm) / (2 * h)
    np.testing.assert_allclose(geo.moment_arms[:, 0, 0], fd, rtol=0, atol=1e-8)


# --------------------------------------------------------------------------
# moving points and couplers: moment arms against finite differences of lengths
# --------------------------------------------------------------------------


def _frames(model, n, seed, lo=-1.2, hi=1.2):
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, hi, size=(n, model.n_coordinates))


def test_moving_points_moment_arms_equal_finite_differences(chain_model):
    m = chain_model
    q = _frames(m, 12, 1)
    # keep m_cond's via point away from its switching ends
    q[:, 1] = np.clip(q[:, 1], -0.9, 0.4)
    geo = muscle_geometry(m, q)
    h = 1e-6
    for k in range(m.n_coordinates):
        dq = np.zeros(m.n_coordinates)
        dq[k] = h
        fd = -(muscle_geometry(m, q + dq).length - muscle_geometry(m, q - dq).length) / (2 * h)
        np.testing.assert_allclose(geo.moment_arms[:, :, k], fd, rtol=0, atol=1e-8,
                                   err_msg=f"coordinate {m.coordinate_names[k]}")
    # the moving point driven by q2 on body a (which q2 does not move) still gives a moment arm about q2
    j = m.muscle_index("m_moving_a")
    assert np.abs(geo.moment_arms[:, j, m.coordinate_index("q2")]).max() > 1e-3
    # and m_moving's z location driven by q1 contributes: compare with the body-only part
    assert np.abs(geo.moment_arms[:, m.muscle_index("m_moving"), 0]).max() > 1e-3


def test_moving_point_location_follows_its_functions(chain_model):
    """The moving insertion of m_moving sits at (fx(q2), fy(q2), fz(q1)) in body b."""
    m = chain_model
    from bonemech.model.functions import SimmSpline

    q = _frames(m, 7, 2)
    geo = muscle_geometry(m, q, moment_arms=False)
    kin = forward_kinematics(m, q, twists=False)
    b = m.body_index("b")
    fx = SimmSpline(KNOTS, 0.05 + 0.02 * np.sin(KNOTS))
    fy = SimmSpline(KNOTS, -0.1 + 0.03 * KNOTS**2 / 4)
    fz = SimmSpline(KNOTS, 0.01 * KNOTS)
    loc = np.stack([fx(q[:, 1]), fy(q[:, 1]), fz(q[:, 0])], axis=1)
    expected = np.einsum("fij,fj->fi", kin.R[:, b], loc) + kin.p[:, b]
    j = m.muscle_index("m_moving")
    idx = sum(len(mu.points) for mu in m.muscles[:j]) + 2  # the insertion, in the flat point table
    np.testing.assert_allclose(geo.points.position[:, idx], expected, rtol=0, atol=1e-12)


def test_coupled_coordinate_moment_arm_is_the_total_derivative(coupled_model):
    m = coupled_model
    k1, k2 = m.coordinate_index("q1"), m.coordinate_index("q2")
    assert m.unlocked_coordinates == (k1,)
    q1 = np.linspace(-1.2, 0.9, 15)
    q = np.stack([q1, coupler_value(q1)], axis=1)
    geo = muscle_geometry(m, q)
    h = 1e-6

    def lengths(x1):
        return muscle_geometry(m, np.stack([x1, coupler_value(x1)], axis=1), moment_arms=False).length

    fd = -(lengths(q1 + h) - lengths(q1 - h)) / (2 * h)
    np.testing.assert_allclose(geo.moment_arms[:, :, k1], fd, rtol=0, atol=1e-8)
    # the dependent coordinate's column is its partial derivative (q2 moved alone: only
    # possible through the uncoupled chain model, which has the same geometry)
    assert geo.moment_arms.shape == (15, m.n_muscles, 2)


def test_coupled_coordinate_is_filled_from_its_independent_one(coupled_model, chain_model):
    """Whatever is passed for the dependent q2, the geometry follows q2 = f(q1)."""
    q1 = np.linspace(-1.0, 1.0, 9)
    garbage = np.stack([q1, np.full_like(q1, 2.2)], axis=1)
    exact = np.stack([q1, coupler_value(q1)], axis=1)
    a = muscle_geometry(coupled_model, garbage)
    b = muscle_geometry(chain_model, exact)  # the uncoupled model at the coupled pose
    np.testing.assert_allclose(a.length, b.length, rtol=0, atol=1e-14)
    # about the dependent coordinate: the derivative along the constraint, as OpenSim
    # reports it: (r1 + r2 c') / c' from the uncoupled model's partial moment arms
    slope = 0.6 * q1 + 0.8
    along = (b.moment_arms[:, :, 0] + b.moment_arms[:, :, 1] * slope[:, None]) / slope[:, None]
    np.testing.assert_allclose(a.moment_arms[:, :, 1], along, rtol=0, atol=1e-12)
    # total about q1 = partial q1 + partial q2 * f'(q1)
    df = 0.6 * q1 + 0.8
    np.testing.assert_allclose(
        a.moment_arms[:, :, 0], b.moment_arms[:, :, 0] + b.moment_arms[:, :, 1] * df[:, None], rtol=0, atol=1e-12
    )


# --------------------------------------------------------------------------
# batches and force lines
# --------------------------------------------------------------------------


def test_batch_over_frames_equals_a_loop_over_frames(chain_model):
    m = chain_model
    q = _frames(m, 25, 3, -2.0, 2.0)
    qdot = _frames(m, 25, 4, -5.0, 5.0)
    geo = muscle_geometry(m, q, qdot)
    fl = muscle_force_lines(m, q)
    for f in range(q.shape[0]):
        one = muscle_geometry(m, q[f : f + 1], qdot[f : f + 1])
        np.testing.assert_allclose(geo.length[f], one.length[0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(geo.speed[f], one.speed[0], rtol=0, atol=1e-13)
        np.testing.assert_allclose(geo.moment_arms[f], one.moment_arms[0], rtol=0, atol=1e-14)
        fl1 = muscle_force_lines(m, q[f])  # a 1-D q is one frame
        np.testing.assert_allclose(fl.direction[f], fl1.direction[0], rtol=0, atol=1e-14)
        np.testing.assert_array_equal(fl.active[f], fl1.active[0])


def _virtual_power(model, q, fl):
    kin = forward_kinematics(model, q)
    A = model.coordinate_affects_body  # (C, B)
    M, C = model.n_muscles, model.n_coordinates
    out = np.zeros((q.shape[0], M, C))
    for k in range(C):
        v = kin.vel[:, k][:, None, :] + np.cross(kin.omega[:, k][:, None, :], fl.position)  # (F, P, 3)
        v = v * A[k, fl.body][None, :, None]
        pw = np.einsum("fpi,fpi->fp", fl.direction, v)
        for j in range(M):
            out[:, j, k] = pw[:, fl.muscle == j].sum(axis=1)
    return out


def test_force_lines_reproduce_moment_arms_by_virtual_power(chain_model):
    """Unit tension: power of the pulls on the bodies = -dL/dt, so sum_p d_p . v_p(k) = r_k."""
    m = chain_model
    q = _frames(m, 10, 5, -2.0, 2.0)
    fl = muscle_force_lines(m, q)
    geo = muscle_geometry(m, q)
    vp = _virtual_power(m, q, fl)
    fixed = [j for j, mu in enumerate(m.muscles) if all(p.kind != "moving" for p in mu.points)]
    assert [m.muscle_names[j] for j in fixed] == ["m_cond", "m_plain"]
    np.testing.assert_allclose(vp[:, fixed], geo.moment_arms[:, fixed], rtol=0, atol=1e-12)


def test_force_lines_of_a_muscle_sum_to_zero_and_vanish_when_inactive(chain_model, conditional_model):
    for m in (chain_model, conditional_model):
        q = _frames(m, 10, 6, -2.0, 2.0)
        fl = muscle_force_lines(m, q)
        assert fl.direction.shape == (10, fl.muscle.size, 3) and fl.position.shape == (10, fl.muscle.size, 3)
        for j in range(m.n_muscles):
            tot = fl.direction[:, fl.muscle == j].sum(axis=1)
            np.testing.assert_allclose(tot, 0.0, rtol=0, atol=1e-14)
        np.testing.assert_array_equal(fl.direction[~fl.active], 0.0)
    # ends of a straight muscle pull along the muscle with unit magnitude
    fl = muscle_force_lines(conditional_model, np.array([[2.0]]))  # via point inactive
    o, i = fl.position[0, 0], fl.position[0, 2]
    u = (i - o) / np.linalg.norm(i - o)
    np.testing.assert_allclose(fl.direction[0, 0], u, atol=1e-14)
    np.testing.assert_allclose(fl.direction[0, 2], -u, atol=1e-14)


def test_force_lines_local_frame_matches_ground(chain_model):
    m = chain_model
    q = _frames(m, 4, 7)
    fl = muscle_force_lines(m, q)
    kin = forward_kinematics(m, q, twists=False)
    Rb = kin.R[:, fl.body]
    np.testing.assert_allclose(np.einsum("fpij,fpj->fpi", Rb, fl.local) + kin.p[:, fl.body], fl.position, atol=1e-14)
    np.testing.assert_allclose(np.einsum("fpij,fpj->fpi", Rb, fl.direction_local), fl.direction, atol=1e-14)


def test_bad_shapes_raise_data_error(chain_model):
    with pytest.raises(DataError, match=r"expected shape \(n_frames, 2\)"):
        muscle_geometry(chain_model, np.zeros((3, 5)))
    with pytest.raises(DataError, match="qdot"):
        muscle_geometry(chain_model, np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(DataError, match="non-finite"):
        muscle_geometry(chain_model, np.array([[0.0, np.nan]]))
