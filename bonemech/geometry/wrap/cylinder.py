"""WrapCylinder::wrapLine of OpenSim 4.6, vectorised over rows.

Source: opensim-core ``OpenSim/Simulation/Wrap/WrapCylinder.cpp`` (wrapLine,
_make_spiral_path, _adjust_tangent_point) at the 4.6 release. The cylinder's
axis is the z axis of its frame, centred on z = 0, of ``length`` (the length
matters only to decide that both tangent points lie beyond its ends).

The steps, as OpenSim takes them:

1. either end point inside the infinite cylinder: INSIDE_RADIUS;
2. closest points of the segment and the axis segment: with no quadrant,
   MANDATORY_WRAP when the segment passes within the radius, else NO_WRAP;
   with a quadrant, the rules of OpenSim's constrained branch (a mandatory
   wrap, a possible wrap, or none);
3. preliminary tangent points r1, r2 in the planes normal to the axis
   through each end point, picked among the four candidates (quadrant rules
   or the largest dot product);
4. the "apex plane" through p1, p2 and an apex on the cylinder picked with a
   ratio of the end points' distances to the axis; r1 and r2 slide along the
   axis to that plane;
5. both tangent points beyond the cylinder's ends: NO_WRAP;
6. the helical arc ``sqrt((R theta)^2 + dz^2)`` with ``theta`` from a signed
   ``atan2`` (OpenSim >= 4.4.1), ``2 pi - theta`` for a long wrap; when the
   path has more than one PathWrap (``single_wrap`` false, OpenSim >= 4.4)
   and the arc is at least two 2 mm segments long, the tangent points are
   tweaked until the straight lines meet the helix within 0.1 degree (up to
   100 restarts), each restart moving a point by 1.5 times its step.
"""

from __future__ import annotations

import numpy as np

from bonemech.geometry.wrap import (
    INSIDE_RADIUS,
    KERNELS,
    MANDATORY_WRAP,
    WRAPPED,
    empty_line,
    surface_rows,
)
from bonemech.geometry.wrap.wrapmath import EPS, LINE_EPSILON, ROUNDOFF_ERROR, dsign, quiet

MAX_ITERATIONS = 100
# "find tangency to within 1 degree": the value is 0.1 degree in OpenSim's source
TANGENCY_THRESHOLD = 0.1 * np.pi / 180.0
SEGMENT = 0.002  # m: OpenSim samples the helix every 2 mm


def _spiral(p1, p2, r1, r2, long_wrap, radius, single_wrap):
    """_make_spiral_path: ``(length, r1, r2)`` after OpenSim's tangency tweaks
    (p1, p2 the segment's end points).

    ``_adjust_tangent_point`` slides r by 1.5 times the step to the point of
    the vertical line through r that is closest to the line from the end
    point p to the helix sample w (OpenSim's ``IntersectLines`` of those two
    lines). That point has r's x and y: the tweaks move the tangent points
    along the axis only, so the radial angle ``theta`` and every horizontal
    quantity stay fixed (while the number of 2 mm samples does), and the loop
    runs on the two z values.
    """
    r1 = r1.copy()
    r2 = r2.copy()
    x1, y1, x2, y2 = r1[:, 0], r1[:, 1], r2[:, 0], r2[:, 1]
    # the axis feet are (0, 0, z): the radial vectors are the xy parts
    theta = np.arctan2(x1 * y2 - y1 * x2, x1 * x2 + y1 * y2)  # signed since OpenSim 4.4.1
    theta = np.where(long_wrap, 2.0 * np.pi - theta, theta)
    rt = radius * theta
    z1, z2 = r1[:, 2], r2[:, 2]
    length = np.sqrt(rt * rt + (z2 - z1) ** 2)
    # tweak only when the path has several wraps (OpenSim >= 4.4) and the helix
    # has a second sample point (at least two 2 mm segments)
    todo = np.flatnonzero(~single_wrap & (np.floor(length / SEGMENT) >= 2))
    if todo.size == 0:
        return length, r1, r2
    ang = np.where(long_wrap, -1.0, 1.0)[todo] * theta[todo]
    a1, b1, a2, b2 = x1[todo], y1[todo], x2[todo], y2[todo]
    px, py, pz = p1[todo, 0], p1[todo, 1], p1[todo, 2]
    qx, qy, qz = p2[todo, 0], p2[todo, 1], p2[todo, 2]
    za, zb = z1[todo].copy(), z2[todo].copy()
    rtt = rt[todo]
    # acos(v_z / |v|) (OpenSim's angle of a direction from the axis) is written
    # atan2(|v_xy|, v_z), with the horizontal lengths fixed through the loop
    h1 = np.sqrt((a1 - px) ** 2 + (b1 - py) ** 2)  # horizontal |r1 - p1|
    h2 = np.sqrt((a2 - qx) ** 2 + (b2 - qy) ** 2)
    n_prev = np.full(todo.size, -1.0)
    ln = length[todo]
    rt2 = rtt * rtt
    # per row, fixed while the number of samples is: t, 1 - t, |w - r|_xy and, for the
    # slide r <- r + 1.5 (z_int - r) with z_int = p_z + s (w_z - p_z), the terms
    # 1.5 (1 - s) p_z and 1.5 s (so that r_z <- A + B w_z - 0.5 r_z)
    t, u = np.zeros(todo.size), np.zeros(todo.size)
    hw1, hw2 = np.zeros(todo.size), np.zeros(todo.size)
    A1, B1, A2, B2 = (np.zeros(todo.size) for _ in range(4))
    # The rows iterate independently: those still moving are packed together (``at``:
    # their places among ``todo``) whenever a quarter of them have stopped, and the
    # stopped ones keep the z values and length they stopped with.
    at = np.arange(todo.size)
    z_out, w_out, l_out = za, zb, ln  # the full arrays; za, zb, ln become the packed ones
    za, zb, ln = za.copy(), zb.copy(), ln.copy()
    rows = [n_prev, t, u, hw1, hw2, A1, B1, A2, B2, a1, b1, a2, b2, ang, px, py, qx, qy, pz, qz, h1, h2, rt2]
    for _ in range(MAX_ITERATIONS):
        nseg = np.floor(ln / SEGMENT)
        go = nseg >= 2
        c = np.flatnonzero(go & (nseg != n_prev))
        if c.size:  # the samples at t = 1/n and 1 - 1/n, where n changed: their horizontal parts
            n_prev[c] = nseg[c]
            tc = 1.0 / nseg[c]
            t[c] = tc
            u[c] = 1.0 - tc
            a1c, b1c, angc = a1[c], b1[c], ang[c]
            cs, sn = np.cos(tc * angc), np.sin(tc * angc)
            wx, wy = cs * a1c - sn * b1c, sn * a1c + cs * b1c
            cs, sn = np.cos((1.0 - tc) * angc), np.sin((1.0 - tc) * angc)
            vx, vy = cs * a1c - sn * b1c, sn * a1c + cs * b1c
            hw1[c] = np.sqrt((wx - a1c) ** 2 + (wy - b1c) ** 2)  # horizontal |w - r1|
            hw2[c] = np.sqrt((vx - a2[c]) ** 2 + (vy - b2[c]) ** 2)
            # parameter along p-w of the point horizontally closest to r
            pxc, pyc, qxc, qyc = px[c], py[c], qx[c], qy[c]
            dx, dy = wx - pxc, wy - pyc
            s1 = ((a1c - pxc) * dx + (b1c - pyc) * dy) / (dx * dx + dy * dy)
            dx, dy = vx - qxc, vy - qyc
            s2 = ((a2[c] - qxc) * dx + (b2[c] - qyc) * dy) / (dx * dx + dy * dy)
            A1[c], B1[c] = 1.5 * (1.0 - s1) * pz[c], 1.5 * s1
            A2[c], B2[c] = 1.5 * (1.0 - s2) * qz[c], 1.5 * s2
        axial = zb - za
        # r1 against the sample at t
        bz = t * axial
        d1 = go & (np.abs(np.arctan2(h1, za - pz) - np.arctan2(hw1, bz)) > TANGENCY_THRESHOLD)
        np.copyto(za, A1 + B1 * (za + bz) - 0.5 * za, where=d1)
        # r2 against the sample at 1 - t, taken with the r1 just moved
        wz = za + u * axial
        d2 = go & (np.abs(np.arctan2(h2, zb - qz) - np.arctan2(hw2, wz - zb)) > TANGENCY_THRESHOLD)
        np.copyto(zb, A2 + B2 * wz - 0.5 * zb, where=d2)
        dz = zb - za
        ln = np.sqrt(rt2 + dz * dz)  # unchanged where nothing moved
        moving = d1 | d2
        n_moving = np.count_nonzero(moving)
        if n_moving < 0.75 * at.size:
            z_out[at], w_out[at], l_out[at] = za, zb, ln
            if n_moving == 0:
                break
            keep = np.flatnonzero(moving)
            at, za, zb, ln = at[keep], za[keep], zb[keep], ln[keep]
            rows = [a[keep] for a in rows]
            (n_prev, t, u, hw1, hw2, A1, B1, A2, B2, a1, b1, a2, b2, ang, px, py, qx, qy, pz, qz, h1, h2,
             rt2) = rows
    else:
        z_out[at], w_out[at], l_out[at] = za, zb, ln
    za, zb, ln = z_out, w_out, l_out
    z1[todo], z2[todo] = za, zb
    length[todo] = ln
    return length, r1, r2


def _comp(x, y, z, ax):
    """Component ``ax`` (0, 1, 2 per row) of the vectors (x, y, z)."""
    return np.where(ax == 0, x, np.where(ax == 1, y, z))


def _unit(x, y, z):
    """WrapMath::NormalizeOrZero of (x, y, z) arrays: ``(ux, uy, uz, magnitude)``."""
    mag = np.sqrt(x * x + y * y + z * z)
    inv = np.where(mag >= EPS, 1.0 / mag, 0.0)
    return x * inv, y * inv, z * inv, mag


@quiet
def wrap_cylinder(obj, method, p1, p2, previous=None, single_wrap=True):
    """WrapCylinder::wrapLine for N segments (see :mod:`bonemech.geometry.wrap`).

    Written on coordinate arrays: the cylinder's axis is z, so OpenSim's
    closest points on the axis are (0, 0, z) and its vector products reduce
    to the few terms below (equal to OpenSim's up to round-off).
    """
    p1 = np.asarray(p1, dtype=float)
    p2 = np.asarray(p2, dtype=float)
    n = p1.shape[0]
    out = empty_line(n)
    if n == 0:
        return out
    rows = surface_rows(obj, n)
    radius = np.asarray(rows.dimensions[:, 0], dtype=float)
    half = 0.5 * np.asarray(rows.dimensions[:, 1], dtype=float)
    ax, sign = rows.wrap_axis, rows.wrap_sign
    single = np.broadcast_to(np.asarray(single_wrap, dtype=bool), (n,))
    x1, y1, z1 = np.ascontiguousarray(p1.T)
    x2, y2, z2 = np.ascontiguousarray(p2.T)
    r_sq = radius * radius
    constrained = sign != 0

    # 1. an end point inside the (infinite) cylinder
    h1 = x1 * x1 + y1 * y1
    h2 = x2 * x2 + y2 * y2
    inside = (h1 < r_sq) | (h2 < r_sq)
    out.code[inside] = INSIDE_RADIUS

    # 2. IntersectLines(p1, p2, (0, 0, -L/2), (0, 0, L/2)): near12 on the segment
    v1x, v1y, v1z, mag1 = _unit(x2 - x1, y2 - y1, z2 - z1)
    denom = v1x * v1x + v1y * v1y  # |vec1 x z|^2
    parallel = np.abs(denom) <= ROUNDOFF_ERROR
    dd = np.where(parallel, 1.0, denom)
    s = (-x1 * v1x - y1 * v1y) / dd
    tax = (-x1 * v1z * v1x - y1 * v1z * v1y + (half + z1) * denom) / dd
    n12x, n12y, n12z = x1 + s * v1x, y1 + s * v1y, z1 + s * v1z
    n00z = -half + tax
    t12 = np.where(parallel, np.nan, s / mag1)
    # parallel lines: OpenSim leaves its (uninitialised) points; NaN here
    n12x, n12y, n12z = (np.where(parallel, np.nan, c) for c in (n12x, n12y, n12z))
    hits = (n12x * n12x + n12y * n12y + (n12z - n00z) ** 2 < r_sq) & (t12 > 0.0) & (t12 < 1.0)
    rc = np.full(n, WRAPPED)
    rc[~constrained & hits] = MANDATORY_WRAP
    live = ~inside & (constrained | hits)
    s1 = dsign(_comp(x1, y1, z1, ax))
    s2 = dsign(_comp(x2, y2, z2, ax))
    either = constrained & ((s1 == sign) | (s2 == sign))
    possible = (s1 != s2) & (dsign(_comp(n12x, n12y, n12z, ax)) != sign)
    rc[either & hits] = MANDATORY_WRAP
    live &= ~(either & ~hits & ~possible)
    sel = np.flatnonzero(live)
    if sel.size == 0:
        return out
    x1, y1, z1, x2, y2, z2 = x1[sel], y1[sel], z1[sel], x2[sel], y2[sel], z2[sel]
    h1, h2 = h1[sel], h2[sel]
    R, rs, axs, sgn, cons = radius[sel], r_sq[sel], ax[sel], sign[sel], constrained[sel]

    # 3. tangent point candidates in the planes z = z1 and z = z2 (p11 = (0, 0, z1))
    d1, d2 = np.sqrt(h1), np.sqrt(h2)  # p11_dist, p22_dist
    def cand(x, y, d):
        ux, uy = x / d, y / d
        dist = R * (R / d)
        ppx, ppy = dist * ux, dist * uy
        w = np.sqrt(rs - dist * dist)
        return ppx - w * uy, ppy + w * ux, ppx + w * uy, ppy - w * ux  # a (x, y), b (x, y)

    ax1, ay1, bx1, by1 = cand(x1, y1, d1)
    ax2, ay2, bx2, by2 = cand(x2, y2, d2)
    # constrained choice (OpenSim's four cases)
    na1, nb1 = np.sqrt(ax1 * ax1 + ay1 * ay1), np.sqrt(bx1 * bx1 + by1 * by1)
    na2, nb2 = np.sqrt(ax2 * ax2 + ay2 * ay2), np.sqrt(bx2 * bx2 + by2 * by2)
    alpha = np.arccos((ax1 * bx2 + ay1 * by2) / (na1 * nb2))
    beta = np.arccos((bx1 * ax2 + by1 * ay2) / (nb1 * na2))
    ab = alpha > beta
    A = dsign(_comp(ax1, ay1, z1, axs)) == sgn
    B = dsign(_comp(bx1, by1, z1, axs)) == sgn
    C = dsign(_comp(ax2, ay2, z2, axs)) == sgn
    D = dsign(_comp(bx2, by2, z2, axs)) == sgn
    # use_ba: r1 = r1b, r2 = r2a (else r1 = r1a, r2 = r2b)
    use_ba = np.where(A & B, C, np.where(A & ~B, False, np.where(~A & B, True,
                      np.where(C, True, np.where(D, False, ~ab)))))
    far = np.where(use_ba, ~ab, ab)
    far = cons & np.where(~A & ~B & ~C & ~D, True, far)
    cx1, cy1 = np.where(use_ba, bx1, ax1), np.where(use_ba, by1, ay1)
    cx2, cy2 = np.where(use_ba, ax2, bx2), np.where(use_ba, ay2, by2)
    # long wrap: sum_r . sum_musc < 0 (sum_r has no z part)
    sum_mx = (cx1 - x1) + (cx2 - x2)
    sum_my = (cy1 - y1) + (cy2 - y2)
    long_wrap = cons & ((cx1 + cx2) * sum_mx + (cy1 + cy2) * sum_my < 0.0)
    # unconstrained choice: the largest dot product of the radial directions
    ia1, ib1 = np.where(na1 >= EPS, 1.0 / na1, 0.0), np.where(nb1 >= EPS, 1.0 / nb1, 0.0)
    ia2, ib2 = np.where(na2 >= EPS, 1.0 / na2, 0.0), np.where(nb2 >= EPS, 1.0 / nb2, 0.0)
    j1 = (ax1 * ax2 + ay1 * ay2) * (ia1 * ia2)
    j2 = (ax1 * bx2 + ay1 * by2) * (ia1 * ib2)
    j3 = (bx1 * ax2 + by1 * ay2) * (ib1 * ia2)
    j4 = (bx1 * bx2 + by1 * by2) * (ib1 * ib2)
    pick1 = (j1 > j2) & (j1 > j3) & (j1 > j4)
    pick2 = ~pick1 & (j2 > j3) & (j2 > j4)
    pick3 = ~pick1 & ~pick2 & (j3 > j4)
    first_a, second_a = pick1 | pick2, pick1 | pick3
    rx1 = np.where(cons, cx1, np.where(first_a, ax1, bx1))
    ry1 = np.where(cons, cy1, np.where(first_a, ay1, by1))
    rx2 = np.where(cons, cx2, np.where(second_a, ax2, bx2))
    ry2 = np.where(cons, cy2, np.where(second_a, ay2, by2))
    rz1, rz2 = z1, z2

    # 4. the apex plane
    t = d1 / (d1 + d2)
    mx, my, mz = x1 + t * (x2 - x1), y1 + t * (y2 - y1), z1 + t * (z2 - z1)  # axispt = (0, 0, mz)
    l1x, l1y, l1z, _ = _unit(x1, y1, z1 - mz)
    l2x, l2y, l2z, _ = _unit(x2, y2, z2 - mz)
    nx, ny, nz = l1y * l2z - l1z * l2y, l1z * l2x - l1x * l2z, l1x * l2y - l1y * l2x
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx / nn, ny / nn, nz / nn  # UnitVec3: NaN for a zero vector, then
    nx, ny, nz, _ = _unit(nx, ny, nz)  # NormalizeOrZero turns NaN into zero
    vx, vy, _, _ = _unit(-ny, nx, np.zeros_like(nx))  # vert1 = dn x n; vert2 = -vert1
    e1x, e1y = R * vx, R * vy
    dist1 = (mx - e1x) ** 2 + (my - e1y) ** 2
    dist2 = (mx + e1x) ** 2 + (my + e1y) ** 2
    use1 = np.where(far, ~(dist1 < dist2), dist1 < dist2)
    apx, apy = np.where(use1, e1x, -e1x), np.where(use1, e1y, -e1y)  # apex = (apx, apy, mz)
    ux, uy, uz, _ = _unit(x1 - apx, y1 - apy, z1 - mz)
    wx, wy, wz, _ = _unit(x2 - apx, y2 - apy, z2 - mz)
    px, py, pz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
    pn = np.sqrt(px * px + py * py + pz * pz)
    px, py, pz = px / pn, py / pn, pz / pn
    dpl = -(x1 * px + y1 * py + z1 * pz)
    # IntersectLineSegPlane of r -+ 10 dn with the plane; the slide is kept when the
    # foot of the new point on OpenSim's line (p11 with direction p22, i.e. the
    # axis unless p22 = 0) is nearer p22 than p11 is
    dp = 20.0 * pz
    okp = ~(np.abs(dp) < LINE_EPSILON)
    dzz = (z1 - z2) ** 2

    def slide(rx, ry, rz, z_other):
        tt = (-dpl - (px * rx + py * ry + pz * (rz - 10.0))) / np.where(okp, dp, 1.0)
        ok = okp & ~((tt < -LINE_EPSILON) | (tt > 1.0 + LINE_EPSILON))
        zp = rz - 10.0 + tt * 20.0
        nearer = (np.abs(z_other) >= EPS) & ((zp - z_other) ** 2 < dzz)
        return np.where(ok & nearer, zp, rz)

    rz1 = slide(rx1, ry1, rz1, z2)
    rz2 = slide(rx2, ry2, rz2, z1)

    # 5. both tangent points beyond the ends of the cylinder
    hs = half[sel]
    beyond = ((rz1 < -hs) | (rz1 > hs)) & ((rz2 < -hs) | (rz2 > hs))
    keep = ~beyond
    if not keep.all():
        sel = sel[keep]
        rx1, ry1, rz1, rx2, ry2, rz2 = rx1[keep], ry1[keep], rz1[keep], rx2[keep], ry2[keep], rz2[keep]
        long_wrap, R = long_wrap[keep], R[keep]
    if sel.size == 0:
        return out

    # 6. the helix (and the tangency tweaks of a path with several wraps)
    r1 = np.stack([rx1, ry1, rz1], axis=1)
    r2 = np.stack([rx2, ry2, rz2], axis=1)
    L, r1, r2 = _spiral(p1[sel], p2[sel], r1, r2, long_wrap, R, single[sel])
    out.code[sel] = rc[sel]
    out.flag[sel] = True
    out.r1[sel] = r1
    out.r2[sel] = r2
    out.length[sel] = L
    return out


wrap_cylinder.batched = True
wrap_cylinder.uses_previous = False  # OpenSim multiplies its previous tangent points by a NaN factor
KERNELS["WrapCylinder"] = wrap_cylinder
