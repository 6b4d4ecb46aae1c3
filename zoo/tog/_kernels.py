"""numba kernels of :mod:`zoo.tog.contact` and :mod:`zoo.tog.pointops` (imported on first use: numba's import is slow)."""
import math

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True)
_jit_fast = numba.njit(cache=True, nogil=True, fastmath=True)


@_jit
def build_grid(xyz, cell):
    n = xyz.shape[0]
    lo = np.empty(3, np.float64)
    dims = np.empty(3, np.int64)
    for a in range(3):
        mn, mx = np.inf, -np.inf
        for i in range(n):
            v = xyz[i, a]
            mn = min(mn, v)
            mx = max(mx, v)
        lo[a] = mn
        dims[a] = int((mx - mn) / cell) + 1
    ncell = dims[0] * dims[1] * dims[2]
    ids = np.empty(n, np.int64)
    c = np.empty(3, np.int64)
    for i in range(n):
        for a in range(3):
            c[a] = min(max(int((xyz[i, a] - lo[a]) / cell), 0), dims[a] - 1)
        ids[i] = (c[0] * dims[1] + c[1]) * dims[2] + c[2]
    order = np.argsort(ids, kind="mergesort")
    starts = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        starts[ids[i] + 1] += 1
    for c in range(ncell):
        starts[c + 1] += starts[c]
    sxyz = np.empty((3, n), np.float64)  # coordinates by axis, in cell order
    for j in range(n):
        for a in range(3):
            sxyz[a, j] = xyz[order[j], a]
    return lo, dims, starts, sxyz, order

@_jit
def knn_range(query, lo, cell, dims, starts, sxyz, order, k, tau_rel, r2max, idx_out, flag_out, q0, q1):
    n = sxyz.shape[1]
    sx, sy, sz = sxyz[0], sxyz[1], sxyz[2]
    dbuf = np.empty(n, np.float64)
    keep = min(k + 2, n)  # the k nearest and the two after them (near-tie test)
    bd = np.empty(keep, np.float64)
    bi = np.empty(keep, np.int64)
    c = np.empty(3, np.int64)
    qv = np.empty(3, np.float64)
    for qi in range(q0, q1):
        for a in range(3):
            qv[a] = query[qi, a]
            c[a] = min(max(int(math.floor((qv[a] - lo[a]) / cell)), 0), dims[a] - 1)
        for s in range(keep):
            bd[s] = np.inf
            bi[s] = -1
        r = 0
        while True:
            for ix in range(max(c[0] - r, 0), min(c[0] + r + 1, dims[0])):
                ex = ix == c[0] - r or ix == c[0] + r
                for iy in range(max(c[1] - r, 0), min(c[1] + r + 1, dims[1])):
                    exy = ex or iy == c[1] - r or iy == c[1] + r
                    iz = max(c[2] - r, 0)
                    while iz < min(c[2] + r + 1, dims[2]):
                        if exy or iz == c[2] - r or iz == c[2] + r:
                            cid = (ix * dims[1] + iy) * dims[2] + iz
                            j0, j1 = starts[cid], starts[cid + 1]
                            if j0 < j1:  # skip a cell that cannot hold a point nearer than the kept ones
                                tx = max(lo[0] + ix * cell - qv[0], qv[0] - lo[0] - (ix + 1) * cell, 0.0)
                                ty = max(lo[1] + iy * cell - qv[1], qv[1] - lo[1] - (iy + 1) * cell, 0.0)
                                tz = max(lo[2] + iz * cell - qv[2], qv[2] - lo[2] - (iz + 1) * cell, 0.0)
                                if tx * tx + ty * ty + tz * tz > bd[keep - 1]:
                                    j1 = j0
                            qx, qy, qz = qv[0], qv[1], qv[2]
                            for j in range(j0, j1):  # distances first (vectorised), then the rare insertions
                                dx = sx[j] - qx
                                dy = sy[j] - qy
                                dz = sz[j] - qz
                                dbuf[j - j0] = dx * dx + dy * dy + dz * dz
                            worst = bd[keep - 1]
                            for t in range(j1 - j0):
                                d = dbuf[t]
                                if d < worst:
                                    s = keep - 1
                                    while s > 0 and bd[s - 1] > d:
                                        bd[s] = bd[s - 1]
                                        bi[s] = bi[s - 1]
                                        s -= 1
                                    bd[s] = d
                                    bi[s] = j0 + t
                                    worst = bd[keep - 1]
                            iz += 1
                        else:  # inside the ring: only its two z faces are new
                            iz = c[2] + r if c[2] + r > iz else iz + 1
            # distance from the query to the cells outside the visited block: they lie in the
            # (up to six) boxes beyond its faces, within the grid
            bound = np.inf
            for a in range(3):
                for side in range(2):
                    if (side == 0 and c[a] - r <= 0) or (side == 1 and c[a] + r + 1 >= dims[a]):
                        continue
                    d2 = 0.0
                    for e in range(3):
                        blo = lo[e]
                        bhi = lo[e] + dims[e] * cell
                        if e == a and side == 0:
                            bhi = lo[a] + (c[a] - r) * cell
                        elif e == a:
                            blo = lo[a] + (c[a] + r + 1) * cell
                        t = max(blo - qv[e], qv[e] - bhi, 0.0)
                        d2 += t * t
                    bound = min(bound, d2)
            if bound == np.inf or bound > bd[keep - 1] * (1.0 + 1e-9) + 1e-12:
                break
            r += 1
        for s in range(k):
            idx_out[qi, s] = order[bi[s]]
        flag = False
        if n > k:
            q2 = qv[0] * qv[0] + qv[1] * qv[1] + qv[2] * qv[2]
            tau = tau_rel * (q2 + r2max) + 1e-12
            if bd[k] - bd[k - 1] <= tau:
                same = True
                for a in range(3):
                    same = same and sxyz[a, bi[k]] == sxyz[a, bi[k - 1]]
                if not same or (keep > k + 1 and bd[k + 1] - bd[k - 1] <= tau):
                    flag = True
        flag_out[qi] = flag

@_jit_fast
def pooled_range(pre, shift, idx, g1, b1, eps1, w2t, b2, g2, b2n, eps2, out, q0, q1):
    """Queries ``q0 .. q1-1``: ``max_j ReLU(LN2(W2 ReLU(LN1(pre[idx_j] − shift)) + b2))``, four
    neighbours at a time (four independent chains of reductions in flight; a last group short of
    four repeats the first neighbour, which leaves the max unchanged). The max is taken on the
    normalised values before LN2's affine (whose sign decides between max and min: the same
    result), the ReLU after it (monotone)."""
    kk = idx.shape[1]
    ch = pre.shape[1]
    co = w2t.shape[1]
    h = np.empty((4, ch), np.float32)
    v = np.empty((4, co), np.float32)
    best = np.empty(co, np.float32)
    inv_ch = np.float32(1.0 / ch)
    inv_co = np.float32(1.0 / co)
    for qi in range(q0, q1):
        for o in range(co):
            best[o] = -np.inf
        for s0 in range(0, kk, 4):
            j0 = idx[qi, s0]
            j1 = idx[qi, s0 + 1] if s0 + 1 < kk else j0
            j2 = idx[qi, s0 + 2] if s0 + 2 < kk else j0
            j3 = idx[qi, s0 + 3] if s0 + 3 < kk else j0
            m0 = np.float32(0.0)
            m1 = np.float32(0.0)
            m2 = np.float32(0.0)
            m3 = np.float32(0.0)
            for i in range(ch):
                sh = shift[qi, i]
                x0 = pre[j0, i] - sh
                x1 = pre[j1, i] - sh
                x2 = pre[j2, i] - sh
                x3 = pre[j3, i] - sh
                h[0, i] = x0
                h[1, i] = x1
                h[2, i] = x2
                h[3, i] = x3
                m0 += x0
                m1 += x1
                m2 += x2
                m3 += x3
            m0 *= inv_ch
            m1 *= inv_ch
            m2 *= inv_ch
            m3 *= inv_ch
            u0 = np.float32(0.0)
            u1 = np.float32(0.0)
            u2 = np.float32(0.0)
            u3 = np.float32(0.0)
            for i in range(ch):
                x0 = h[0, i] - m0
                x1 = h[1, i] - m1
                x2 = h[2, i] - m2
                x3 = h[3, i] - m3
                h[0, i] = x0
                h[1, i] = x1
                h[2, i] = x2
                h[3, i] = x3
                u0 += x0 * x0
                u1 += x1 * x1
                u2 += x2 * x2
                u3 += x3 * x3
            r0 = np.float32(1.0) / np.sqrt(u0 * inv_ch + eps1)
            r1 = np.float32(1.0) / np.sqrt(u1 * inv_ch + eps1)
            r2 = np.float32(1.0) / np.sqrt(u2 * inv_ch + eps1)
            r3 = np.float32(1.0) / np.sqrt(u3 * inv_ch + eps1)
            for i in range(ch):
                gi, bi = g1[i], b1[i]
                h[0, i] = max(h[0, i] * r0 * gi + bi, np.float32(0.0))
                h[1, i] = max(h[1, i] * r1 * gi + bi, np.float32(0.0))
                h[2, i] = max(h[2, i] * r2 * gi + bi, np.float32(0.0))
                h[3, i] = max(h[3, i] * r3 * gi + bi, np.float32(0.0))
            for o in range(co):
                bo = b2[o]
                v[0, o] = bo
                v[1, o] = bo
                v[2, o] = bo
                v[3, o] = bo
            for i in range(ch):
                y0 = h[0, i]
                y1 = h[1, i]
                y2 = h[2, i]
                y3 = h[3, i]
                for o in range(co):
                    w = w2t[i, o]
                    v[0, o] += y0 * w
                    v[1, o] += y1 * w
                    v[2, o] += y2 * w
                    v[3, o] += y3 * w
            m0 = np.float32(0.0)
            m1 = np.float32(0.0)
            m2 = np.float32(0.0)
            m3 = np.float32(0.0)
            for o in range(co):
                m0 += v[0, o]
                m1 += v[1, o]
                m2 += v[2, o]
                m3 += v[3, o]
            m0 *= inv_co
            m1 *= inv_co
            m2 *= inv_co
            m3 *= inv_co
            u0 = np.float32(0.0)
            u1 = np.float32(0.0)
            u2 = np.float32(0.0)
            u3 = np.float32(0.0)
            for o in range(co):
                x0 = v[0, o] - m0
                x1 = v[1, o] - m1
                x2 = v[2, o] - m2
                x3 = v[3, o] - m3
                v[0, o] = x0
                v[1, o] = x1
                v[2, o] = x2
                v[3, o] = x3
                u0 += x0 * x0
                u1 += x1 * x1
                u2 += x2 * x2
                u3 += x3 * x3
            r0 = np.float32(1.0) / np.sqrt(u0 * inv_co + eps2)
            r1 = np.float32(1.0) / np.sqrt(u1 * inv_co + eps2)
            r2 = np.float32(1.0) / np.sqrt(u2 * inv_co + eps2)
            r3 = np.float32(1.0) / np.sqrt(u3 * inv_co + eps2)
            for o in range(co):
                z0 = v[0, o] * r0
                z1 = v[1, o] * r1
                z2 = v[2, o] * r2
                z3 = v[3, o] * r3
                y = max(z0, z1, z2, z3) if g2[o] >= 0 else min(z0, z1, z2, z3)
                best[o] = max(best[o], y * g2[o] + b2n[o])
        for o in range(co):
            out[qi, o] = max(best[o], np.float32(0.0))


@_jit
def fps_range(xyz, dist0, n, first, idx_out, b0, b1):
    """Farthest point sampling of rows ``b0 .. b1-1``, as :func:`zoo.tog.pointops.farthest_point_sample`
    computes it: ``dist0`` the distances to the first picks, then per pick ``Σ (p − c)²`` in
    float32 and the first index of the largest distance."""
    num = xyz.shape[1]
    dist = np.empty(num, np.float32)
    for b in range(b0, b1):
        for j in range(num):
            dist[j] = dist0[b, j]
        for i in range(first):
            idx_out[b, i] = i
        for i in range(first, n):
            nxt = 0
            best = dist[0]
            for j in range(1, num):
                if dist[j] > best:
                    best = dist[j]
                    nxt = j
            idx_out[b, i] = nxt
            cx, cy, cz = xyz[b, nxt, 0], xyz[b, nxt, 1], xyz[b, nxt, 2]
            for j in range(num):
                dx = xyz[b, j, 0] - cx
                dy = xyz[b, j, 1] - cy
                dz = xyz[b, j, 2] - cz
                d = dx * dx + dy * dy
                d = d + dz * dz
                if d < dist[j]:
                    dist[j] = d


@_jit
def ball_query_range(d2, r2, k, idx_out, r0, r1):
    """Rows ``r0 .. r1-1`` of ``d2 (R, N)``: the first ``k`` indices with ``d2 <= r2``, padded with
    the first (or, with none, the nearest point), as :func:`zoo.tog.pointops.ball_query`."""
    num = d2.shape[1]
    for r in range(r0, r1):
        cnt = 0
        for j in range(num):
            if d2[r, j] <= r2:
                idx_out[r, cnt] = j
                cnt += 1
                if cnt == k:
                    break
        if cnt == 0:
            best = d2[r, 0]
            arg = 0
            for j in range(1, num):
                if d2[r, j] < best:
                    best = d2[r, j]
                    arg = j
            idx_out[r, 0] = arg
            cnt = 1
        for s in range(cnt, k):
            idx_out[r, s] = idx_out[r, 0]


@_jit
def smallest_range(d, k, val_out, idx_out, r0, r1):
    """Rows ``r0 .. r1-1`` of ``d (R, N)``: the ``k`` smallest values ascending and their indices
    (equal values: lower index first)."""
    num = d.shape[1]
    for r in range(r0, r1):
        for s in range(k):
            val_out[r, s] = np.inf
            idx_out[r, s] = -1
        for j in range(num):
            x = d[r, j]
            if x < val_out[r, k - 1] or idx_out[r, k - 1] < 0:
                s = k - 1
                while s > 0 and (val_out[r, s - 1] > x or idx_out[r, s - 1] < 0):
                    val_out[r, s] = val_out[r, s - 1]
                    idx_out[r, s] = idx_out[r, s - 1]
                    s -= 1
                val_out[r, s] = x
                idx_out[r, s] = j
