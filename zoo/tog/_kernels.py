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
def query_order(query, cell):
    """A permutation of the queries ``(Q, 3)`` that lists them cell by cell of a grid of side
    ``cell`` over their bounding box (a counting sort), so that consecutive queries are near."""
    nq = query.shape[0]
    lo = np.empty(3, np.float64)
    dims = np.empty(3, np.int64)
    side = cell
    for _ in range(64):  # coarser cells where the queries spread over more than 2**21 of them
        tot = 1
        for a in range(3):
            mn, mx = np.inf, -np.inf
            for i in range(nq):
                mn = min(mn, query[i, a])
                mx = max(mx, query[i, a])
            lo[a] = mn
            dims[a] = int((mx - mn) / side) + 1
            tot *= dims[a]
        if tot <= 2 ** 21:
            break
        side *= 2.0
    ids = np.empty(nq, np.int64)
    counts = np.zeros(dims[0] * dims[1] * dims[2] + 1, np.int64)
    for i in range(nq):
        cid = 0
        for a in range(3):
            cid = cid * dims[a] + min(max(int((query[i, a] - lo[a]) / side), 0), dims[a] - 1)
        ids[i] = cid
        counts[cid + 1] += 1
    for c in range(len(counts) - 1):
        counts[c + 1] += counts[c]
    perm = np.empty(nq, np.int64)
    for i in range(nq):
        perm[counts[ids[i]]] = i
        counts[ids[i]] += 1
    return perm


@_jit
def knn_range(query, perm, lo, cell, dims, starts, sxyz, order, k, tau_rel, r2max, idx_out, flag_out, q0, q1):
    """The queries ``perm[q0 .. q1-1]`` (:func:`query_order`: consecutive queries near each
    other). Each search starts from an upper bound of its ``k + 2``-th nearest distance, the
    previous query's plus their separation (the distance to the ``m``-th nearest point is
    1-Lipschitz in the query), which prunes cells and insertions from the start. The result
    does not depend on the bound: a bound below the ``k + 2``-th distance leaves fewer than
    ``k + 2`` points kept, and that search runs again without it."""
    n = sxyz.shape[1]
    sx, sy, sz = sxyz[0], sxyz[1], sxyz[2]
    dbuf = np.empty(n, np.float64)
    keep = min(k + 2, n)  # the k nearest and the two after them (near-tie test)
    bd = np.empty(keep, np.float64)
    bi = np.empty(keep, np.int64)
    c = np.empty(3, np.int64)
    qv = np.empty(3, np.float64)
    pv = np.zeros(3, np.float64)
    prev = np.inf  # the previous query's keep-th nearest distance (not squared)
    pi = q0
    while pi < q1:
        qi = perm[pi]
        for a in range(3):
            qv[a] = query[qi, a]
            c[a] = min(max(int(math.floor((qv[a] - lo[a]) / cell)), 0), dims[a] - 1)
        lim = np.inf
        if prev < np.inf:
            sep = math.sqrt((qv[0] - pv[0]) ** 2 + (qv[1] - pv[1]) ** 2 + (qv[2] - pv[2]) ** 2)
            lim = (prev + sep) ** 2 * (1.0 + 1e-9) + 1e-12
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
                                if tx * tx + ty * ty + tz * tz > min(bd[keep - 1], lim):
                                    j1 = j0
                            qx, qy, qz = qv[0], qv[1], qv[2]
                            for j in range(j0, j1):  # distances first (vectorised), then the rare insertions
                                dx = sx[j] - qx
                                dy = sy[j] - qy
                                dz = sz[j] - qz
                                dbuf[j - j0] = dx * dx + dy * dy + dz * dz
                            worst = min(bd[keep - 1], lim)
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
                                    worst = min(bd[keep - 1], lim)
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
            if bound == np.inf or bound > min(bd[keep - 1], lim) * (1.0 + 1e-9) + 1e-12:
                break
            r += 1
        if bi[keep - 1] < 0:  # the bound was below the keep-th distance: search again without it
            prev = np.inf
            continue
        prev = math.sqrt(bd[keep - 1])
        for a in range(3):
            pv[a] = qv[a]
        pi += 1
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


@_jit_fast
def contact_in_range(pre, query, wx, idx, g1, b1, eps1, h_out, base, q0, q1):
    """Queries ``q0 .. q1-1``: row ``(q − base)·k + j`` of ``h_out`` is
    ``ReLU(LN1(pre[idx[q, j]] − W_x query[q]))`` (the input of the contact MLP's hidden layer;
    ``wx (3, C)`` the first layer's coordinate columns, transposed). ``pre`` and ``wx`` come
    centred over the channels (each row of ``pre``, each row of ``wx``), so that their difference
    has mean zero and LN1 needs only its variance."""
    kk = idx.shape[1]
    ch = pre.shape[1]
    inv_ch = np.float32(1.0 / ch)
    sh = np.empty(ch, np.float32)
    for qi in range(q0, q1):
        qx, qy, qz = query[qi, 0], query[qi, 1], query[qi, 2]
        for i in range(ch):
            sh[i] = qx * wx[0, i] + qy * wx[1, i] + qz * wx[2, i]
        for s in range(kk):
            row = (qi - base) * kk + s
            j = idx[qi, s]
            u = np.float32(0.0)
            for i in range(ch):
                x = pre[j, i] - sh[i]
                h_out[row, i] = x
                u += x * x
            r = np.float32(1.0) / np.sqrt(u * inv_ch + eps1)
            for i in range(ch):
                h_out[row, i] = max(h_out[row, i] * r * g1[i] + b1[i], np.float32(0.0))


@_jit_fast
def contact_out_range(v, k, g2, b2n, eps2, out, base, q0, q1):
    """Queries ``q0 .. q1-1``: ``out[q] = max_j ReLU(LN2(v[(q − base)·k + j]))`` (``v`` the
    hidden layer's output, bias included, from weights and bias centred over the outputs: each
    row has mean zero and LN2 needs only its variance)."""
    co = v.shape[1]
    inv_co = np.float32(1.0 / co)
    best = np.empty(co, np.float32)
    for qi in range(q0, q1):
        for o in range(co):
            best[o] = np.float32(0.0)  # ReLU after the max: the max with 0
        for s in range(k):
            row = (qi - base) * k + s
            u = np.float32(0.0)
            for o in range(co):
                u += v[row, o] * v[row, o]
            r = np.float32(1.0) / np.sqrt(u * inv_co + eps2)
            for o in range(co):
                best[o] = max(best[o], v[row, o] * r * g2[o] + b2n[o])
        for o in range(co):
            out[qi, o] = best[o]
