"""Muscle paths over wrap surfaces on tiny models (no OpenSim; see
test_wrap_opensim.py for the comparisons with OpenSim 4.6).

Checks:
- closed form: a cylinder on a pin's axis, the path in a plane normal to it:
  length = tangent segments + R * angle and moment arm = R;
- where OpenSim's tangent points are exact, its moment arm equals -dL/dq (a
  central difference of our own lengths); where they are not (a tilted
  cylinder), MomentArmSolver's value differs from -dL/dq and bonemech reports
  MomentArmSolver's;
- force lines: a wrapped muscle's load on the wrap body is the two unit
  vectors along its straight segments at the tangent points; the pulls of a
  muscle sum to zero; the virtual power of the force lines gives the moment
  arms (OpenSim's stale tangent points included);
- the batch over frames equals a loop over frames, and muscles without wraps
  are unchanged by the wraps of the others;
- ``opensim_defects=False`` and the ``kernels`` override; a missing kernel is a
  clear ModelError.
"""

from __future__ import annotations

import numpy as np
import pytest

from bonemech.errors import ModelError
from bonemech.geometry import wrap as wrapmod
from bonemech.geometry.kinematics import forward_kinematics
from bonemech.geometry.paths import muscle_force_lines, muscle_geometry, path_table
from bonemech.geometry.wrap.path import wrap_table
from bonemech.io.osim import read_osim
from tests.geometry import test_paths as tiny
from tests.geometry import wrap_models as wm

R_AX = 0.1  # radius of the cylinder on the pin axis


def axis_cylinder_text(tilt=(0.0, 0.0, 0.0), z=(0.0, 0.0)) -> str:
    """A pin about z at the ground origin, a cylinder of radius R_AX on ground
    around the pin's axis (tilted by ``tilt``), a muscle from a ground point to
    a link point at heights ``z``."""
    link = tiny.body_xml("link", 1.0, (0.1, 0, 0))
    joint = tiny.pin_xml("pin", "/ground", "/bodyset/link", "q", rng=(-np.pi, np.pi))
    mus = tiny.muscle_xml("m", [tiny.point_xml("o", "/ground", (0.0, 0.25, z[0])),
                                tiny.point_xml("i", "/bodyset/link", (0.3, 0.0, z[1]))],
                          wraps=wm.path_wraps([wm.path_wrap_xml("ax")]))
    return wm.model_with_ground_wraps("axis", [wm.cylinder_xml("ax", R_AX, 0.5, rot=tilt)], [link], [joint], [mus])


@pytest.fixture(scope="module")
def axis_model(tmp_path_factory):
    return read_osim(tiny.write_model(tmp_path_factory.mktemp("ax"), "axis", axis_cylinder_text()))


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    return read_osim(tiny.write_model(tmp_path_factory.mktemp("wchain"), "wrap_chain", wm.chain_text()))


def _chain_frames(m, n, seed):
    rng = np.random.default_rng(seed)
    lo = np.array([c.range[0] for c in m.coordinates])
    hi = np.array([c.range[1] for c in m.coordinates])
    return rng.uniform(lo, hi, size=(n, m.n_coordinates))


def test_cylinder_on_the_joint_axis_closed_form(axis_model):
    """The insertion turns on a circle of radius 0.3 about the cylinder's axis: once
    wrapped, L = sqrt(a^2 - R^2) + sqrt(b^2 - R^2) + R * phi and r = -dL/dq = -R
    (the path winds the other way as q grows)."""
    m = axis_model
    q = np.linspace(-np.pi, np.pi, 721)[:, None]
    geo = muscle_geometry(m, q)
    a, b = 0.25, 0.3
    # angle between the ground point (at 90 deg) and the insertion (at q)
    gap = np.abs(np.angle(np.exp(1j * (np.pi / 2 - q[:, 0]))))
    phi = gap - np.arccos(R_AX / a) - np.arccos(R_AX / b)
    wrapped = phi > 1e-9
    L = np.where(wrapped, np.sqrt(a**2 - R_AX**2) + np.sqrt(b**2 - R_AX**2) + R_AX * phi,
                 np.sqrt(a**2 + b**2 - 2 * a * b * np.cos(gap)))
    np.testing.assert_allclose(geo.length[:, 0], L, rtol=0, atol=1e-12)
    assert 100 < wrapped.sum() < 600  # both regimes are in the sweep
    r = geo.moment_arms[wrapped, 0, 0]
    np.testing.assert_allclose(np.abs(r), R_AX, rtol=0, atol=1e-12)
    assert np.all(geo.wraps.slot_active[wrapped, 0]) and not np.any(geo.wraps.slot_active[~wrapped & (phi < -1e-6), 0])


def _fd_moment_arm(m, q, h=1e-6):
    qp, qm = q.copy(), q.copy()
    qp[:, 0] += h
    qm[:, 0] -= h
    return -(muscle_geometry(m, qp, moment_arms=False).length - muscle_geometry(m, qm, moment_arms=False).length) / (2 * h)


def test_moment_arm_is_minus_dl_dq_only_where_the_tangent_points_are_exact(tmp_path, axis_model):
    q = np.linspace(-2.5, 2.5, 41)[:, None]
    geo = muscle_geometry(axis_model, q)
    np.testing.assert_allclose(geo.moment_arms[:, 0, 0], _fd_moment_arm(axis_model, q)[:, 0], rtol=0, atol=1e-8)
    # a tilted cylinder and points off the plane: OpenSim's apex-plane tangent points are
    # approximate, and MomentArmSolver's generalized force is not the derivative of the length
    tilted = read_osim(tiny.write_model(tmp_path, "tilted", axis_cylinder_text(tilt=(0.4, 0.3, 0.0), z=(0.08, -0.06))))
    geo = muscle_geometry(tilted, q)
    wrapped = geo.wraps.slot_active[:, 0]
    diff = np.abs(geo.moment_arms[:, 0, 0] - _fd_moment_arm(tilted, q)[:, 0])
    assert wrapped.sum() > 10
    assert diff[wrapped].max() > 1e-5 and diff[~wrapped].max() < 1e-8


def test_net_load_on_the_wrap_body_is_the_two_segment_directions(chain):
    """Muscle 'two' runs ground -> b over a cylinder on body a, where it has no point:
    with a unit tension body a receives u(r1 -> previous point) + u(r2 -> next point)."""
    m = chain
    q = _chain_frames(m, 40, 1)
    fl = muscle_force_lines(m, q)
    geo = muscle_geometry(m, q)
    wp = geo.wraps
    j = m.muscle_index("two")
    a = m.body_index("a")
    on_a = (fl.muscle == j) & (fl.body == a)
    i = list(wp.muscles).index(j)
    P = path_table(m).body.size
    g_cyl = wrap_table(m).first_wrap[i] + 1  # its PathWraps: cyl_g (ground), cyl_a
    pushed = 0
    for f in range(q.shape[0]):
        path = list(wp.path[f, i, : wp.count[f, i]])
        net = fl.direction[f, on_a].sum(axis=0)
        s1 = P + 2 * g_cyl
        if s1 not in path:
            np.testing.assert_allclose(net, 0.0, atol=1e-14)
            continue
        pushed += 1
        k = path.index(s1)
        X = wp.located[f]
        u_in = X[path[k - 1]] - X[s1]
        u_out = X[path[k + 2]] - X[s1 + 1]
        expected = u_in / np.linalg.norm(u_in) + u_out / np.linalg.norm(u_out)
        np.testing.assert_allclose(net, expected, atol=1e-13)
        assert np.linalg.norm(net) > 1e-3  # it does push on a
    assert pushed > 5


def test_force_lines_of_a_wrapped_muscle_sum_to_zero(chain):
    m = chain
    q = _chain_frames(m, 30, 2)
    fl = muscle_force_lines(m, q)
    P = path_table(m).body.size
    G = wrap_table(m).pw_object.size
    assert fl.direction.shape == (30, P + 2 * G, 3) and fl.muscle.shape == (P + 2 * G,)
    for j in range(m.n_muscles):
        np.testing.assert_allclose(fl.direction[:, fl.muscle == j].sum(axis=1), 0.0, atol=1e-13)
    np.testing.assert_array_equal(fl.direction[~fl.active], 0.0)
    kin = forward_kinematics(m, q, twists=False)
    Rb = kin.R[:, fl.body]
    np.testing.assert_allclose(np.einsum("fpij,fpj->fpi", Rb, fl.local) + kin.p[:, fl.body], fl.position, atol=1e-14)


@pytest.mark.parametrize("defects", [True, False])
def test_force_lines_reproduce_moment_arms_by_virtual_power(chain, defects):
    """sum_p d_p . (v_k + w_k x P_p) over a muscle's points = its moment arm about k,
    with OpenSim's cached tangent points (defects) and without them."""
    m = chain
    q = _chain_frames(m, 25, 3)
    fl = muscle_force_lines(m, q, opensim_defects=defects)
    geo = muscle_geometry(m, q, opensim_defects=defects)
    vp = tiny._virtual_power(m, q, fl)
    fixed = [j for j, mu in enumerate(m.muscles) if all(p.kind != "moving" for p in mu.points)]
    assert "two" in [m.muscle_names[j] for j in fixed]
    np.testing.assert_allclose(vp[:, fixed], geo.moment_arms[:, fixed], rtol=0, atol=1e-12)


def test_batch_over_frames_equals_a_loop_and_other_muscles_are_untouched(chain):
    m = chain
    q = _chain_frames(m, 12, 4)
    qd = np.random.default_rng(5).uniform(-2, 2, q.shape)
    geo = muscle_geometry(m, q, qd)
    for f in range(q.shape[0]):
        one = muscle_geometry(m, q[f : f + 1], qd[f : f + 1])
        np.testing.assert_allclose(geo.length[f], one.length[0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(geo.moment_arms[f], one.moment_arms[0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(geo.speed[f], one.speed[0], rtol=0, atol=1e-14)
    # the muscle without wraps is the straight-line path
    j = m.muscle_index("plain")
    pts = geo.points
    t = path_table(m)
    d = pts.position[:, t.start[j + 1] - 1] - pts.position[:, t.start[j]]
    np.testing.assert_allclose(geo.length[:, j], np.linalg.norm(d, axis=1), atol=1e-15)


def test_every_wrap_situation_occurs_in_the_chain_model(chain):
    """The chain model's sweep has wraps that occur and that do not, several wraps on a
    path, a range that keeps a wrap off a segment, and the inactive object never wraps."""
    m = chain
    q = _chain_frames(m, 400, 6)
    wp = muscle_geometry(m, q, moment_arms=False).wraps
    wt = wrap_table(m)
    frac = wp.slot_active[:, ::2].mean(axis=0)
    names = [m.wrap_objects[o].name for o in wt.pw_object]
    for g, nm in enumerate(names):
        if nm == "off":
            assert frac[g] == 0.0
        else:
            assert 0.0 < frac[g] < 1.0, (nm, frac[g])
    i = list(wp.muscles).index(m.muscle_index("three"))
    assert (wp.count[:, i] >= 3 + 4).any()  # two wraps at once on muscle 'three'
    # 'ranged': cyl_a_px may wrap only between points 3 and 4
    i = list(wp.muscles).index(m.muscle_index("ranged"))
    P = path_table(m).body.size
    g0 = wt.first_wrap[i]
    start = path_table(m).start[m.muscle_index("ranged")]
    for f in np.flatnonzero(wp.slot_active[:, 2 * g0]):
        path = list(wp.path[f, i, : wp.count[f, i]])
        k = path.index(P + 2 * g0)
        assert path[k - 1] == start + 2 and path[k + 2] == start + 3


def test_opensim_defects_off_uses_current_tangent_points(chain):
    m = chain
    q = _chain_frames(m, 60, 7)
    a = muscle_geometry(m, q)
    b = muscle_geometry(m, q, opensim_defects=False)
    j2 = [m.muscle_index(n) for n in ("two", "three", "cond_moving")]
    assert np.abs(a.length[:, j2] - b.length[:, j2]).max() > 1e-6  # OpenSim's stale points change them
    np.testing.assert_array_equal(b.wraps.located, b.wraps.position)
    j = m.muscle_index("plain")
    np.testing.assert_array_equal(a.length[:, j], b.length[:, j])


def test_kernel_override_and_missing_kernel(chain, monkeypatch):
    m = chain
    q = _chain_frames(m, 5, 8)
    calls = []
    cyl = wrapmod.KERNELS["WrapCylinder"]

    def spy(*args):
        calls.append(args[2].shape[0])
        return cyl(*args)

    spy.batched = True
    a = muscle_geometry(m, q, kernels={"WrapCylinder": spy})
    assert calls and np.array_equal(a.length, muscle_geometry(m, q).length)
    monkeypatch.delitem(wrapmod.KERNELS, "WrapSphere")
    with pytest.raises(ModelError, match=r"no wrap kernel for WrapSphere 'sph_a' \(muscle 'three'\)"):
        muscle_geometry(m, q)


def test_kernels_that_read_the_previous_wrap_get_opensims_memory(chain):
    """A kernel without ``uses_previous = False`` is called segment by segment with
    OpenSim's previous-wrap memory: fresh (r1 = r2 = sv = -inf, c1 = NaN) before any
    wrap, the PathWrap's last kept result afterwards, and always factor = NaN."""
    m = chain
    q = _chain_frames(m, 20, 9)
    cyl = wrapmod.KERNELS["WrapCylinder"]
    seen = []

    def reader(obj, method, p1, p2, previous, single):
        assert previous is not None and previous.n == p1.shape[0]
        seen.append(previous)
        return cyl(obj, method, p1, p2, previous, single)

    reader.batched = True
    geo = muscle_geometry(m, q, kernels={"WrapCylinder": reader})
    np.testing.assert_array_equal(geo.length, muscle_geometry(m, q).length)
    first = seen[0]
    assert np.all(first.r1 == -np.inf) and np.all(first.sv == -np.inf) and np.isnan(first.c1).all()
    kept = 0
    for pv in seen:
        assert np.isnan(pv.factor).all()
        fresh = np.all(pv.r1 == -np.inf, axis=1)
        assert np.all(np.isfinite(pv.r1[~fresh]) | np.isnan(pv.r1[~fresh]))
        assert np.all(pv.length[fresh] == 0.0)
        kept += int((~fresh).sum())
    assert kept > 0


def test_a_wrap_without_the_flag_is_not_inserted_and_opensim_defects_reach_kernels(axis_model, monkeypatch):
    """OpenSim inserts a wrap only with wrap points (the kernels' aFlag): a kernel that
    returns MANDATORY_WRAP without the flag leaves the straight path. A kernel taking
    ``opensim_defects`` gets False from muscle_geometry(..., opensim_defects=False)."""
    from dataclasses import replace

    m = axis_model
    q = np.linspace(-np.pi, np.pi, 181)[:, None]
    cyl = wrapmod.KERNELS["WrapCylinder"]

    def unflagged(*args):
        return replace(cyl(*args), flag=np.zeros(args[2].shape[0], dtype=bool))

    unflagged.batched = True
    unflagged.uses_previous = False
    geo = muscle_geometry(m, q, kernels={"WrapCylinder": unflagged})
    assert not geo.wraps.slot_active.any()
    ref = muscle_geometry(m, q)
    assert ref.wraps.slot_active.any()
    pts = ref.points
    np.testing.assert_allclose(geo.length[:, 0], np.linalg.norm(pts.position[:, 1] - pts.position[:, 0], axis=1),
                               rtol=0, atol=1e-15)
    seen = []

    def with_option(obj, method, p1, p2, previous=None, single_wrap=True, *, opensim_defects=True):
        seen.append(opensim_defects)
        return cyl(obj, method, p1, p2, previous, single_wrap)

    muscle_geometry(m, q, kernels={"WrapCylinder": with_option}, opensim_defects=False)
    muscle_geometry(m, q, kernels={"WrapCylinder": with_option})
    assert seen and seen[0] is True  # explicit kernels are used as given
    monkeypatch.setitem(wrapmod.KERNELS, "WrapCylinder", with_option)  # a registered kernel with the keyword
    seen.clear()
    muscle_geometry(m, q, opensim_defects=False)
    assert seen and not any(seen)


def test_kernel_results_taken_again_equal_a_fresh_computation(chain, monkeypatch):
    """apply_wraps reuses a kernel's result when a later pass gives a PathWrap a segment it
    already wrapped (same end points, bit for bit); without that memo the paths, lengths,
    moment arms and speeds are the same, bit for bit (the chain model has paths with two
    and three wraps, which take several passes)."""
    from bonemech.geometry.wrap import path as wpath

    m = chain
    q = _chain_frames(m, 40, 11)
    qd = np.random.default_rng(12).uniform(-2, 2, q.shape)
    reused = []
    real = wpath._Memo.lookup

    def spy(self, key, x):
        found, out = real(self, key, x)
        reused.append(int(found.sum()))
        return found, out

    monkeypatch.setattr(wpath._Memo, "lookup", spy)
    with_memo = muscle_geometry(m, q, qd)
    assert sum(reused) > 0  # the memo was used on this sweep
    monkeypatch.setattr(wpath, "_Memo", lambda *a: None)
    fresh = muscle_geometry(m, q, qd)
    for a, b in ((with_memo.length, fresh.length), (with_memo.moment_arms, fresh.moment_arms),
                 (with_memo.speed, fresh.speed), (with_memo.wraps.path, fresh.wraps.path),
                 (with_memo.wraps.located, fresh.wraps.located)):
        assert np.array_equal(a, b, equal_nan=True)


def test_packed_tangency_loop_equals_the_loop_over_all_rows():
    """The cylinder's tangency tweaks pack out the rows that stopped moving; each row
    alone (nothing to pack) gives the same z values and length, bit for bit."""
    from bonemech.geometry.wrap.cylinder import _spiral

    rng = np.random.default_rng(3)
    n = 60
    R = np.full(n, 0.04)
    ang = rng.uniform(0.3, 2.5, n)
    a0 = rng.uniform(0, 2 * np.pi, n)
    r1 = np.stack([R * np.cos(a0), R * np.sin(a0), rng.uniform(-0.05, 0.05, n)], axis=1)
    r2 = np.stack([R * np.cos(a0 + ang), R * np.sin(a0 + ang), rng.uniform(-0.05, 0.05, n)], axis=1)
    # end points off the surface along the tangents, lifted along the axis
    t1 = np.stack([np.sin(a0), -np.cos(a0), np.zeros(n)], axis=1)
    t2 = np.stack([-np.sin(a0 + ang), np.cos(a0 + ang), np.zeros(n)], axis=1)
    p1 = r1 + rng.uniform(0.05, 0.2, n)[:, None] * t1 + np.c_[0, 0, 1] * rng.uniform(-0.1, 0.1, n)[:, None]
    p2 = r2 + rng.uniform(0.05, 0.2, n)[:, None] * t2 + np.c_[0, 0, 1] * rng.uniform(-0.1, 0.1, n)[:, None]
    long_wrap = rng.random(n) < 0.2
    single = np.zeros(n, dtype=bool)
    with np.errstate(all="ignore"):
        L, s1, s2 = _spiral(p1, p2, r1, r2, long_wrap, R, single)
        for i in range(n):
            Li, a, b = _spiral(p1[i:i + 1], p2[i:i + 1], r1[i:i + 1], r2[i:i + 1], long_wrap[i:i + 1], R[i:i + 1],
                               single[i:i + 1])
            assert Li[0] == L[i] and np.array_equal(a[0], s1[i]) and np.array_equal(b[0], s2[i])
    assert np.any(s1[:, 2] != r1[:, 2])  # the tweaks moved tangent points
