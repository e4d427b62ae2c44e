"""Numba kernels of the clipped 3D Voronoi (PEBI) builder (:mod:`.clipped_3d`).

A cell is a convex polyhedron in half-edge form (vertices with coordinates and the three
labels of the planes that made each one; half-edges with origin, next, twin and face;
faces with the label of their plane, counter-clockwise about the outward normal), cut in
place.  A label below ``n`` is the bisector with site ``label``; ``n + p`` is plane ``p``
of the plane table (the domain's hull planes, then the cut planes of a prism's convex
pieces).

Clipping by a plane keeps the vertices with signed distance ``<= eps``.  Around every
vertex outside, the edges that cross get one new vertex (shared by the edge's two faces);
every face cut is closed by one new edge, and the cap face is the cycle of the twins of
those edges, read off the topology, so no geometry decides the order.  Faces wholly
inside are not touched, so a cut costs about the number of vertices it removes.

Neighbours come from a grid of buckets, shell after shell of buckets around the site's,
through a heap: a site is clipped by once every unseen site is known to be farther
(``t h + dmin``), and the cell is certified when the next one is farther than twice its
farthest vertex.

Hot loops pass few arrays to non-inlined functions and never rebind an array (numba
then keeps reference counts in the loop, several times slower).

The assembly kernels below name the vertices, compute them, find the close pairs,
clean and match the faces without sorting all records.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .._threads import parallel_pays

STATUS_OK = 0
STATUS_UNCERTIFIED = 1  # (unused: the bucket search runs until certified)
STATUS_EMPTY = 2  # nothing left (a piece of a prism that misses the cell)
STATUS_OVERFLOW = 3  # working arrays too small: retry with larger capacities
STATUS_DEGENERATE = 4  # the cut did not close into one cycle (round-off); retry
STATUS_BIG = 5  # more than ``hcap`` candidate neighbours: the cell so far is returned
#: a cut puts its new vertex on an end of the edge within this many clipping tolerances of
#: the plane (not interpolated: a grazing edge would put it anywhere along the edge)
_GRAZE = 10.0


# --------------------------------------------------------------------------- half-edge cell
# A cell is a convex polyhedron in half-edge form, modified in place by every cut:
#   vx[v]        coordinates, vi[v] = (three generator labels, one outgoing half-edge, -)
#   he[h]        (origin, next in the face, twin, face, new vertex on its edge)
#   fa[f]        (label, one half-edge, stamp, in->out half-edge, out->in, cap half-edge)
#   st           counters (see the _N* constants); vl/fl list the live vertices/faces
_NV = 0      # live vertices (vl[:nv])
_NF = 1      # live faces (flst[:nf])
_VTOP = 2    # slots used (high-water marks) and free stacks
_HTOP = 3
_FTOP = 4
_VFREE = 5
_HFREE = 6
_FFREE = 7
_STAMP = 8


@njit(cache=True)
def _he_template(init_vx, init_vg, init_fl, init_fptr, init_fv):
    """Half-edge form of the start polyhedron (faces CCW about the outward normal)."""
    nv = init_vx.shape[0]
    nf = init_fl.size
    nh = init_fptr[nf]
    vi = np.full((nv, 5), -1, np.int64)
    he = np.full((nh, 5), -1, np.int64)
    fa = np.full((nf, 6), -1, np.int64)
    for v in range(nv):
        vi[v, 0] = init_vg[v, 0]
        vi[v, 1] = init_vg[v, 1]
        vi[v, 2] = init_vg[v, 2]
    for f in range(nf):
        a = init_fptr[f]
        b = init_fptr[f + 1]
        fa[f, 0] = init_fl[f]
        fa[f, 1] = a
        for k in range(a, b):
            he[k, 0] = init_fv[k]
            he[k, 1] = k + 1 if k + 1 < b else a
            he[k, 3] = f
            vi[init_fv[k], 3] = k
    for h in range(nh):
        u = he[h, 0]
        w = he[he[h, 1], 0]
        for g in range(nh):
            if he[g, 0] == w and he[he[g, 1], 0] == u:
                he[h, 2] = g
                break
    return vi, he, fa


@njit(cache=True)
def _he_clip(cell, scratch, plane, eps, rr, site):
    """Cut the cell by ``n . x <= off`` (``plane = (nx, ny, nz, off, lab)``, ``lab`` its
    label) in place; ``cell = (vx, vi, he, fa, st)`` is the half-edge structure and its
    state, ``scratch = (d, vl, flst, vfree, hfree, ffree, touched, dele, newl)`` working
    space, ``site = (sx, sy, sz)``.

    Returns 0 unchanged, 1 cut (``rr[0]`` is then the largest squared distance of a vertex
    from ``(sx, sy, sz)``), 2 empty, 3 overflow, 4 degenerate (the structure is then
    unusable: the caller drops the cell)."""
    vx, vi, he, fa, st = cell
    d, vl, flst, vfree, hfree, ffree, touched, dele, newl = scratch
    nx, ny, nz, off, lab = plane
    sx, sy, sz = site
    nv = st[_NV]
    nout = 0
    for i in range(nv):
        v = vl[i]
        dv = nx * vx[v, 0] + ny * vx[v, 1] + nz * vx[v, 2] - off
        d[v] = dv
        if dv > eps:
            nout += 1
    if nout == 0:
        return 0
    if nout == nv:
        return 2
    maxv = vx.shape[0]
    maxh = he.shape[0]
    maxf = fa.shape[0]
    st[_STAMP] += 1
    stamp = st[_STAMP]
    nt = 0
    nd = 0
    nnew = 0
    # pass A: around every outside vertex, the edges that cross get a new vertex
    for i in range(nv):
        v = vl[i]
        if d[v] <= eps:
            continue
        h0 = vi[v, 3]
        h = h0
        guard = 0
        while True:
            w = he[he[h, 1], 0]
            f = he[h, 3]
            if fa[f, 2] != stamp:
                fa[f, 2] = stamp
                fa[f, 3] = -1
                fa[f, 4] = -1
                touched[nt] = f
                nt += 1
            if d[w] <= eps:
                # h: v (out) -> w (in); its twin w -> v is in -> out
                if st[_VFREE] > 0:
                    st[_VFREE] -= 1
                    x = vfree[st[_VFREE]]
                elif st[_VTOP] < maxv:
                    x = st[_VTOP]
                    st[_VTOP] += 1
                else:
                    return 3
                tw = he[h, 2]
                # an end within _GRAZE * eps of the plane is the new vertex: an edge
                # (nearly) in the plane meets it anywhere (round-off), and w may lie
                # just outside (0 < d[w] <= eps), where the line meets the plane beyond w
                if d[v] <= _GRAZE * eps:
                    t = 1.0
                elif d[w] >= -_GRAZE * eps:
                    t = 0.0
                else:
                    t = d[w] / (d[w] - d[v])
                vx[x, 0] = vx[w, 0] + t * (vx[v, 0] - vx[w, 0])
                vx[x, 1] = vx[w, 1] + t * (vx[v, 1] - vx[w, 1])
                vx[x, 2] = vx[w, 2] + t * (vx[v, 2] - vx[w, 2])
                f2 = he[tw, 3]
                vi[x, 0] = fa[f2, 0]
                vi[x, 1] = fa[f, 0]
                vi[x, 2] = lab
                d[x] = 0.0
                he[h, 4] = x
                he[tw, 4] = x
                if fa[f, 4] >= 0:
                    return 4
                fa[f, 4] = h
                if fa[f2, 2] != stamp:
                    fa[f2, 2] = stamp
                    fa[f2, 3] = -1
                    fa[f2, 4] = -1
                    touched[nt] = f2
                    nt += 1
                if fa[f2, 3] >= 0:
                    return 4
                fa[f2, 3] = tw
                newl[nnew] = x
                nnew += 1
            else:
                dele[nd] = h
                nd += 1
            h = he[he[h, 2], 1]
            guard += 1
            if h == h0:
                break
            if guard > maxh:
                return 4
    # pass B: rewire the faces that are cut, free the ones left outside
    ncut = 0
    capf = -1
    if st[_FFREE] > 0:
        st[_FFREE] -= 1
        capf = ffree[st[_FFREE]]
    elif st[_FTOP] < maxf:
        capf = st[_FTOP]
        st[_FTOP] += 1
    else:
        return 3
    first_cap = -1
    for k in range(nt):
        f = touched[k]
        hi = fa[f, 3]
        ho = fa[f, 4]
        if hi < 0 and ho < 0:
            fa[f, 0] = -1  # dead
            continue
        if hi < 0 or ho < 0:
            return 4
        if st[_HFREE] >= 2:
            st[_HFREE] -= 1
            e = hfree[st[_HFREE]]
            st[_HFREE] -= 1
            c = hfree[st[_HFREE]]
        elif st[_HTOP] + 2 <= maxh:
            e = st[_HTOP]
            c = e + 1
            st[_HTOP] += 2
        else:
            return 3
        xf = he[hi, 4]
        yf = he[ho, 4]
        he[e, 0] = xf
        he[e, 1] = ho
        he[e, 2] = c
        he[e, 3] = f
        he[c, 0] = yf
        he[c, 2] = e
        he[c, 3] = capf
        he[hi, 1] = e
        he[ho, 0] = yf
        vi[xf, 3] = e
        fa[f, 1] = hi
        fa[f, 5] = c
        if first_cap < 0:
            first_cap = c
        ncut += 1
    if ncut != nnew or ncut < 3:
        return 4
    for k in range(nt):
        f = touched[k]
        if fa[f, 0] < 0:
            continue
        c = fa[f, 5]
        f2 = he[he[fa[f, 3], 2], 3]
        he[c, 1] = fa[f2, 5]
    c = first_cap
    m = 0
    while True:
        c = he[c, 1]
        m += 1
        if c == first_cap or m > ncut:
            break
    if m != ncut:
        return 4
    fa[capf, 0] = lab
    fa[capf, 1] = first_cap
    fa[capf, 2] = stamp
    # free the half-edges and vertices outside, list the live vertices and faces
    for k in range(nd):
        hfree[st[_HFREE]] = dele[k]
        st[_HFREE] += 1
    m = 0
    r2 = 0.0
    for i in range(nv):
        v = vl[i]
        if d[v] <= eps:
            vl[m] = v
            m += 1
            q = (vx[v, 0] - sx) ** 2 + (vx[v, 1] - sy) ** 2 + (vx[v, 2] - sz) ** 2
            if q > r2:
                r2 = q
        else:
            vfree[st[_VFREE]] = v
            st[_VFREE] += 1
    for k in range(nnew):
        v = newl[k]
        vl[m] = v
        m += 1
        q = (vx[v, 0] - sx) ** 2 + (vx[v, 1] - sy) ** 2 + (vx[v, 2] - sz) ** 2
        if q > r2:
            r2 = q
    rr[0] = r2
    st[_NV] = m
    nf = st[_NF]
    m = 0
    for i in range(nf):
        f = flst[i]
        if fa[f, 0] >= 0:
            flst[m] = f
            m += 1
        else:
            ffree[st[_FFREE]] = f
            st[_FFREE] += 1
    flst[m] = capf
    st[_NF] = m + 1
    return 1


# --------------------------------------------------------------------------- neighbours
@njit(cache=True)
def bucket_sites(px, py, pz, gx, gy, gz, h, nx, ny, nz):
    """Counting sort of the sites into a grid of ``nx * ny * nz`` cubic buckets of side
    ``h`` from ``(gx, gy, gz)``: returns (start, ids), bucket ``b`` holds
    ``ids[start[b]:start[b + 1]]`` (increasing)."""
    n = px.size
    nb = nx * ny * nz
    bk = np.empty(n, np.int64)
    start = np.zeros(nb + 1, np.int64)
    for s in range(n):
        b = _bucket(px[s], py[s], pz[s], gx, gy, gz, h, nx, ny, nz)
        bk[s] = b
        start[b + 1] += 1
    for b in range(nb):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    ids = np.empty(n, np.int64)
    for s in range(n):
        ids[fill[bk[s]]] = s
        fill[bk[s]] += 1
    return start, ids


@njit(cache=True, inline="always")
def _axis_bucket(x, g, h, m):
    i = int((x - g) / h)
    if i < 0:
        i = 0
    if i > m - 1:
        i = m - 1
    return i


@njit(cache=True, inline="always")
def _bucket(x, y, z, gx, gy, gz, h, nx, ny, nz):
    return (_axis_bucket(x, gx, h, nx) * ny + _axis_bucket(y, gy, h, ny)) * nz + \
        _axis_bucket(z, gz, h, nz)


@njit(cache=True, inline="always")
def _less(da, ia, db, ib):
    return da < db or (da == db and ia < ib)


@njit(cache=True)
def _heap_push(hd, hi, size, dv, iv):
    k = size
    hd[k] = dv
    hi[k] = iv
    while k > 0:
        p = (k - 1) >> 1
        if _less(hd[p], hi[p], hd[k], hi[k]):
            break
        t = hd[p]
        hd[p] = hd[k]
        hd[k] = t
        u = hi[p]
        hi[p] = hi[k]
        hi[k] = u
        k = p
    return size + 1


@njit(cache=True)
def _heap_pop(hd, hi, size):
    size -= 1
    hd[0] = hd[size]
    hi[0] = hi[size]
    k = 0
    while True:
        a = 2 * k + 1
        if a >= size:
            break
        b = a + 1
        c = a
        if b < size and _less(hd[b], hi[b], hd[a], hi[a]):
            c = b
        if _less(hd[k], hi[k], hd[c], hi[c]):
            break
        t = hd[c]
        hd[c] = hd[k]
        hd[k] = t
        u = hi[c]
        hi[c] = hi[k]
        hi[k] = u
        k = c
    return size


@njit(cache=True, inline="always")
def _gap(x, lo, hi):
    if x < lo:
        return lo - x
    if x > hi:
        return x - hi
    return 0.0


@njit(cache=True)
def _max_r2(vx, vl, nv, sx, sy, sz):
    r2 = 0.0
    for i in range(nv):
        v = vl[i]
        q = (vx[v, 0] - sx) ** 2 + (vx[v, 1] - sy) ** 2 + (vx[v, 2] - sz) ** 2
        if q > r2:
            r2 = q
    return r2


@njit(cache=True)
def _clip_part(lo, hi, items, sites, buckets, planes, template, limits, ends, out, p):
    """Clip items ``lo .. hi - 1`` into the out_* region starting at ``used[p]`` (ending
    at ``ends = (v1, f1, e1)``).  Returns the first item not done (``hi`` when all are).
    The tuples are those of :func:`clip_parts`; ``template = (init_vx, tvi, the, tfa)``
    the initial cell as half-edges."""
    item_site, item_pptr, item_planes, item_sign = items
    px, py, pz = sites
    bstart, bids, grid, dims = buckets
    pn, po = planes
    init_vx, tvi, the, tfa = template
    n, eps, maxv, maxf, hcap, big = limits
    v1, f1, e1 = ends
    out_vx, out_vg, out_fl, out_flen, out_fv, item_nv, item_nf, status, used = out
    maxh = 6 * maxv
    vx = np.empty((maxv, 3))
    vi = np.empty((maxv, 5), np.int64)
    he = np.empty((maxh, 5), np.int64)
    fa = np.empty((maxf, 6), np.int64)
    d = np.empty(maxv)
    vl = np.empty(maxv, np.int64)
    flst = np.empty(maxf, np.int64)
    vfree = np.empty(maxv, np.int64)
    hfree = np.empty(maxh, np.int64)
    ffree = np.empty(maxf, np.int64)
    touched = np.empty(maxf, np.int64)
    dele = np.empty(maxh, np.int64)
    newl = np.empty(maxv, np.int64)
    stt = np.zeros(9, np.int64)
    cell = (vx, vi, he, fa, stt)
    scratch = (d, vl, flst, vfree, hfree, ffree, touched, dele, newl)
    rr = np.zeros(1)
    hd = np.empty(hcap)
    hx = np.empty(hcap, np.int64)
    gx, gy, gz, h = grid[0], grid[1], grid[2], grid[3]
    nx, ny, nz = dims[0], dims[1], dims[2]
    nv0 = init_vx.shape[0]
    nh0 = the.shape[0]
    nf0 = tfa.shape[0]
    cv = used[p, 0]
    cf = used[p, 1]
    cfv = used[p, 2]
    for r in range(lo, hi):
        s = item_site[r]
        sx = px[s]
        sy = py[s]
        sz = pz[s]
        for v in range(nv0):
            for a in range(3):
                vx[v, a] = init_vx[v, a]
            for a in range(5):
                vi[v, a] = tvi[v, a]
            vl[v] = v
        for e in range(nh0):
            for a in range(5):
                he[e, a] = the[e, a]
        for f in range(nf0):
            for a in range(6):
                fa[f, a] = tfa[f, a]
            flst[f] = f
        stt[_NV] = nv0
        stt[_NF] = nf0
        stt[_VTOP] = nv0
        stt[_HTOP] = nh0
        stt[_FTOP] = nf0
        stt[_VFREE] = 0
        stt[_HFREE] = 0
        stt[_FFREE] = 0
        st = STATUS_OK
        # the piece's own planes first (the order of the cuts does not change the cell,
        # and a small piece is certified sooner)
        for e in range(item_pptr[r], item_pptr[r + 1]):
            pl = item_planes[e]
            sg = item_sign[e]
            code = _he_clip(cell, scratch, (sg * pn[pl, 0], sg * pn[pl, 1], sg * pn[pl, 2],
                                            sg * po[pl], n + pl), eps, rr, (sx, sy, sz))
            if code == 2:
                st = STATUS_EMPTY
                break
            elif code == 3:
                st = STATUS_OVERFLOW
                break
            elif code == 4:
                st = STATUS_DEGENERATE
                break
        r2 = _max_r2(vx, vl, stt[_NV], sx, sy, sz)
        hs = np.int64(0)  # not a literal: one signature of the heap helpers
        t = 0 if st == STATUS_OK else -1
        bi = _axis_bucket(sx, gx, h, nx)
        bj = _axis_bucket(sy, gy, h, ny)
        bk = _axis_bucket(sz, gz, h, nz)
        dmin = min(sx - (gx + bi * h), gx + (bi + 1) * h - sx,
                   sy - (gy + bj * h), gy + (bj + 1) * h - sy,
                   sz - (gz + bk * h), gz + (bk + 1) * h - sz)
        if dmin < 0.0:
            dmin = 0.0
        tmax = max(bi, nx - 1 - bi, bj, ny - 1 - bj, bk, nz - 1 - bk)
        while t >= 0:
            # the buckets at Chebyshev distance t from the site's bucket
            for i in range(max(bi - t, 0), min(bi + t, nx - 1) + 1):
                gxi = _gap(sx, gx + i * h, gx + (i + 1) * h)
                for j in range(max(bj - t, 0), min(bj + t, ny - 1) + 1):
                    gyj = _gap(sy, gy + j * h, gy + (j + 1) * h)
                    full = abs(i - bi) == t or abs(j - bj) == t
                    k1 = min(bk + t, nz - 1)
                    k = max(bk - t, 0) if full else bk - t
                    while k <= k1:
                        if k >= 0:
                            gzk = _gap(sz, gz + k * h, gz + (k + 1) * h)
                            if gxi * gxi + gyj * gyj + gzk * gzk <= 4.0 * r2:
                                b = (i * ny + j) * nz + k
                                for q in range(bstart[b], bstart[b + 1]):
                                    jj = bids[q]
                                    if jj == s:
                                        continue
                                    dj2 = (px[jj] - sx) ** 2 + (py[jj] - sy) ** 2 + \
                                        (pz[jj] - sz) ** 2
                                    if dj2 <= 4.0 * r2 and st == STATUS_OK:
                                        if hs == hcap:
                                            st = big
                                        else:
                                            hs = _heap_push(hd, hx, hs, dj2, jj)
                        if full:
                            k += 1
                        else:
                            k += 2 * t
            if st != STATUS_OK:
                break
            if t >= tmax:
                lim = np.inf
            else:
                lim = t * h + dmin
                lim = lim * lim
            certified = False
            while hs > 0 and hd[0] < lim:
                dj2 = hd[0]
                j = hx[0]
                hs = _heap_pop(hd, hx, hs)
                if dj2 > 4.0 * r2:
                    certified = True
                    break
                ux = px[j] - sx
                uy = py[j] - sy
                uz = pz[j] - sz
                dj = np.sqrt(dj2)
                ux /= dj
                uy /= dj
                uz /= dj
                off = ux * (sx + 0.5 * (px[j] - sx)) + uy * (sy + 0.5 * (py[j] - sy)) + \
                    uz * (sz + 0.5 * (pz[j] - sz))
                code = _he_clip(cell, scratch, (ux, uy, uz, off, j), eps, rr, (sx, sy, sz))
                if code == 1:
                    r2 = rr[0]
                elif code == 2:
                    st = STATUS_EMPTY
                    break
                elif code == 3:
                    st = STATUS_OVERFLOW
                    break
                elif code == 4:
                    st = STATUS_DEGENERATE
                    break
            if st != STATUS_OK or certified or t >= tmax or lim > 4.0 * r2:
                break
            t += 1
        nv = stt[_NV]
        nf = stt[_NF]
        nfv = stt[_HTOP] - stt[_HFREE]
        if st != STATUS_OK and st != STATUS_BIG:
            nv = 0
            nf = 0
            nfv = 0
        if cv + nv > v1 or cf + nf > f1 or cfv + nfv > e1:
            used[p, 0] = cv
            used[p, 1] = cf
            used[p, 2] = cfv
            return r
        status[r] = st
        for i in range(nv):
            v = vl[i]
            vi[v, 4] = i
            for a in range(3):
                out_vx[cv + i, a] = vx[v, a]
                out_vg[cv + i, a] = vi[v, a]
        e0 = cfv
        bad = False
        for i in range(nf):
            f = flst[i]
            out_fl[cf + i] = fa[f, 0]
            h0 = fa[f, 1]
            e = h0
            c = 0
            bad = False
            while True:
                if cfv >= e0 + nfv:
                    bad = True
                    break
                out_fv[cfv] = vi[he[e, 0], 4]
                cfv += 1
                c += 1
                e = he[e, 1]
                if e == h0:
                    break
            out_flen[cf + i] = c
            if bad:
                break
        if bad or cfv != e0 + nfv:
            status[r] = STATUS_DEGENERATE
            cfv = e0
            nv = 0
            nf = 0
        cv += nv
        cf += nf
        item_nv[r] = nv
        item_nf[r] = nf
    used[p, 0] = cv
    used[p, 1] = cf
    used[p, 2] = cfv
    return hi


def clip_parts(part_lo, part_hi, items, sites, buckets, planes, init, limits, regions, out,
               stop):
    """Clip the items of every part (``part_lo[p] .. part_hi[p] - 1``), part ``p`` into its
    own output region ``vb[p]:vb[p + 1]`` (vertices), ``fb`` (faces), ``eb`` (face
    entries, vertex numbers local to the item); the parts run in parallel where the work
    pays for the threads (the parallel kernel is compiled only then).

    An item is the cell of site ``item_site[r]``, clipped by the bisectors of the other
    sites in increasing distance (a grid of buckets, ``grid = (x0, y0, z0, h)``,
    ``dims``, sites of bucket ``b`` ``bids[bstart[b]:bstart[b + 1]]``) until the security
    radius certifies it (the next site is farther than twice the farthest vertex), after
    the planes ``item_planes[item_pptr[r]:item_pptr[r + 1]]`` (``item_sign`` -1 flips
    the half-space).  More than ``hcap`` candidates at once: status ``big``
    (STATUS_OVERFLOW: retry with more; STATUS_BIG: keep the cell clipped so far).
    ``stop[p]`` is the first item of the part not done (the region was full),
    ``used[p]`` the end of the region's data; ``status[r]`` is STATUS_*.

    The inputs come in tuples: ``items = (item_site, item_pptr, item_planes, item_sign)``,
    ``sites = (px, py, pz)``, ``buckets = (bstart, bids, grid, dims)``, ``planes = (pn,
    po)`` (the domain's half-spaces), ``init = (init_vx, init_vg, init_fl, init_fptr,
    init_fv)`` (the domain as the initial cell), ``limits = (n, eps, maxv, maxf, hcap,
    big)``, ``regions = (vb, fb, eb)``, ``out = (out_vx, out_vg, out_fl, out_flen, out_fv,
    item_nv, item_nf, status, used)``."""
    lo = int(part_lo[0]) if part_lo.size else 0
    hi = int(part_hi[-1]) if part_hi.size else 0
    kernel = _clip_parts_parallel if parallel_pays(hi - lo) else _clip_parts_serial
    return kernel(part_lo, part_hi, items, sites, buckets, planes, init, limits, regions, out,
                  stop)


@njit(cache=True)
def _template(init):
    init_vx, init_vg, init_fl, init_fptr, init_fv = init
    tvi, the, tfa = _he_template(init_vx, init_vg, init_fl, init_fptr, init_fv)
    return (init_vx, tvi, the, tfa)


@njit(cache=True)
def _one_part(p, part_lo, part_hi, items, sites, buckets, planes, template, limits, regions,
              out, stop):
    vb, fb, eb = regions
    used = out[8]
    used[p, 0] = vb[p]
    used[p, 1] = fb[p]
    used[p, 2] = eb[p]
    stop[p] = _clip_part(part_lo[p], part_hi[p], items, sites, buckets, planes, template,
                         limits, (vb[p + 1], fb[p + 1], eb[p + 1]), out, p)


@njit(cache=True)
def _clip_parts_serial(part_lo, part_hi, items, sites, buckets, planes, init, limits, regions,
                       out, stop):
    template = _template(init)
    for p in range(part_lo.size):
        _one_part(p, part_lo, part_hi, items, sites, buckets, planes, template, limits,
                  regions, out, stop)


@njit(cache=True, parallel=True)
def _clip_parts_parallel(part_lo, part_hi, items, sites, buckets, planes, init, limits,
                         regions, out, stop):
    template = _template(init)
    for p in prange(part_lo.size):
        _one_part(p, part_lo, part_hi, items, sites, buckets, planes, template, limits,
                  regions, out, stop)


@njit(cache=True)
def compact_parts(vb, fb, eb, used, out_vx, out_vg, out_fl, out_flen, out_fv):
    """Move the data of every part down behind the part before (in place); returns the
    totals (vertices, faces, entries)."""
    cv = used[0, 0]
    cf = used[0, 1]
    ce = used[0, 2]
    for p in range(1, vb.size - 1):
        for v in range(vb[p], used[p, 0]):
            for a in range(3):
                out_vx[cv, a] = out_vx[v, a]
                out_vg[cv, a] = out_vg[v, a]
            cv += 1
        for f in range(fb[p], used[p, 1]):
            out_fl[cf] = out_fl[f]
            out_flen[cf] = out_flen[f]
            cf += 1
        for e in range(eb[p], used[p, 2]):
            out_fv[ce] = out_fv[e]
            ce += 1
    return cv, cf, ce

@njit(cache=True)
def globalize(item_nv, item_nf, flen, fv, vbase):
    """Face entries (vertex numbers local to their item) + the item's first vertex record
    (``vbase`` plus the vertices of the items before)."""
    cv = vbase
    f = 0
    e = 0
    for r in range(item_nv.size):
        for _ in range(item_nf[r]):
            for _k in range(flen[f]):
                fv[e] += cv
                e += 1
            f += 1
        cv += item_nv[r]


# --------------------------------------------------------------------------- assembly
@njit(cache=True)
def name_vertices(vg, vsite, num_sites):
    """Distinct vertices by the sorted quadruple (site, three generators) of every record.

    Returns ``(uid, first, keys)``: the vertex of every record, the first record of every
    vertex and its sorted quadruple.  Vertices are numbered by their smallest generator (a
    site), then by the rest of the quadruple."""
    m = vsite.size
    key = np.empty((m, 4), np.int32)
    cnt = np.zeros(num_sites + 1, np.int64)
    for r in range(m):
        a0 = vsite[r]
        a1 = vg[r, 0]
        a2 = vg[r, 1]
        a3 = vg[r, 2]
        # sorting network of four
        if a0 > a1:
            a0, a1 = a1, a0
        if a2 > a3:
            a2, a3 = a3, a2
        if a0 > a2:
            a0, a2 = a2, a0
        if a1 > a3:
            a1, a3 = a3, a1
        if a1 > a2:
            a1, a2 = a2, a1
        key[r, 0] = a0
        key[r, 1] = a1
        key[r, 2] = a2
        key[r, 3] = a3
        cnt[a0 + 1] += 1
    for s in range(num_sites):
        cnt[s + 1] += cnt[s]
    fill = cnt[:-1].copy()
    perm = np.empty(m, np.int64)
    for r in range(m):
        s = key[r, 0]
        perm[fill[s]] = r
        fill[s] += 1
    uid = np.empty(m, np.int64)
    first = np.empty(m, np.int64)
    u = 0
    for s in range(num_sites):
        a = cnt[s]
        b = cnt[s + 1]
        # insertion sort of the group by (key1, key2, key3), stable
        for i in range(a + 1, b):
            x = perm[i]
            j = i - 1
            while j >= a:
                y = perm[j]
                if key[y, 1] > key[x, 1] or (key[y, 1] == key[x, 1] and (
                        key[y, 2] > key[x, 2] or (key[y, 2] == key[x, 2] and
                                                  key[y, 3] > key[x, 3]))):
                    perm[j + 1] = y
                    j -= 1
                else:
                    break
            perm[j + 1] = x
        for i in range(a, b):
            x = perm[i]
            if i > a:
                y = perm[i - 1]
                if key[y, 1] == key[x, 1] and key[y, 2] == key[x, 2] and \
                        key[y, 3] == key[x, 3]:
                    uid[x] = u - 1
                    continue
            first[u] = x
            uid[x] = u
            u += 1
    first = first[:u].copy()
    keys = np.empty((u, 4), np.int64)
    for i in range(u):
        for c in range(4):
            keys[i, c] = key[first[i], c]
    return uid, first, keys


@njit(cache=True, inline="always")
def _two_sum(a, b):
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True, inline="always")
def _two_prod(a, b):
    p = a * b
    c = 134217729.0 * a
    ah = c - (c - a)
    al = a - ah
    c = 134217729.0 * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit(cache=True)
def _residuals(keys_i, pts, normals, offsets, n, y, w, r):
    """Residuals ``r[j] = w[j] (b_j - a_j . y)`` of the three plane equations of a vertex
    (``y`` relative to its first site), the products and sums compensated (about twice
    the working precision), ``w[j]`` the row scale."""
    s0 = keys_i[0]
    for j in range(3):
        lab = keys_i[j + 1]
        acc = 0.0
        cmp = 0.0
        if lab < n:
            # (u . u) / 2 - u . y, u = p_lab - p_s0 as an unevaluated sum uh + ul
            for k in range(3):
                uh, ul = _two_sum(pts[lab, k], -pts[s0, k])
                p, e = _two_prod(uh, 0.5 * uh)
                acc, e2 = _two_sum(acc, p)
                cmp += e + e2 + uh * ul
                p, e = _two_prod(uh, -y[k])
                acc, e2 = _two_sum(acc, p)
                cmp += e + e2 - ul * y[k]
        else:
            pl = lab - n
            acc = offsets[pl]
            for k in range(3):
                p, e = _two_prod(-normals[pl, k], pts[s0, k] + y[k])
                # (pts + y) rounded: its error enters through a second product
                sh, sl = _two_sum(pts[s0, k], y[k])
                acc, e2 = _two_sum(acc, p)
                cmp += e + e2 - normals[pl, k] * sl
        r[j] = w[j] * (acc + cmp)


@njit(cache=True)
def vertex_coords(keys, pts, normals, offsets, n, x0, tol):
    """Coordinates of the vertices named by ``keys`` (sorted quadruples, the first a site):
    the three planes relative to the first site, solved by Cramer's rule and refined with
    compensated residuals, so near-degenerate vertices (slivers of near-cospherical
    sites) are as accurate as the data allow.

    The name is trusted only where it is certified: the system is not singular and its
    solution lies within ``tol`` of ``x0`` (where the cell's clipping put the vertex).
    Elsewhere the vertex keeps ``x0`` (``ok`` False): near a degenerate vertex the
    clipping's combinatorics are those of a tiny perturbation, and the intersection of
    the three planes named may be anywhere."""
    u = keys.shape[0]
    out = np.empty((u, 3))
    ok = np.ones(u, np.bool_)
    A = np.empty((3, 3))
    b = np.empty(3)
    w = np.empty(3)
    r = np.empty(3)
    y = np.empty(3)
    for i in range(u):
        s0 = keys[i, 0]
        bx = pts[s0, 0]
        by = pts[s0, 1]
        bz = pts[s0, 2]
        for j in range(3):
            lab = keys[i, j + 1]
            if lab < n:
                ux = pts[lab, 0] - bx
                uy = pts[lab, 1] - by
                uz = pts[lab, 2] - bz
                nu = np.sqrt(ux * ux + uy * uy + uz * uz)
                A[j, 0] = ux / nu
                A[j, 1] = uy / nu
                A[j, 2] = uz / nu
                b[j] = 0.5 * nu
                w[j] = 1.0 / nu
            else:
                pl = lab - n
                A[j, 0] = normals[pl, 0]
                A[j, 1] = normals[pl, 1]
                A[j, 2] = normals[pl, 2]
                b[j] = offsets[pl] - (normals[pl, 0] * bx + normals[pl, 1] * by +
                                      normals[pl, 2] * bz)
                w[j] = 1.0
        c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
        c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
        c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
        det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
        if not abs(det) > 1e-13:
            ok[i] = False
            for a in range(3):
                out[i, a] = x0[i, a]
            continue
        c10 = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
        c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
        c12 = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
        c20 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
        c21 = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
        c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        # inverse = adjugate / det; y = inv @ b
        y[0] = (c00 * b[0] + c10 * b[1] + c20 * b[2]) / det
        y[1] = (c01 * b[0] + c11 * b[1] + c21 * b[2]) / det
        y[2] = (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det
        if abs(det) < 1e-3:
            # iterative refinement (the error shrinks by about cond * 1e-16 a step)
            for _ in range(3):
                _residuals(keys[i], pts, normals, offsets, n, y, w, r)
                y[0] += (c00 * r[0] + c10 * r[1] + c20 * r[2]) / det
                y[1] += (c01 * r[0] + c11 * r[1] + c21 * r[2]) / det
                y[2] += (c02 * r[0] + c12 * r[1] + c22 * r[2]) / det
        x = bx + y[0]
        yy = by + y[1]
        z = bz + y[2]
        dd = (x - x0[i, 0]) ** 2 + (yy - x0[i, 1]) ** 2 + (z - x0[i, 2]) ** 2
        if not dd <= tol * tol:
            ok[i] = False
            for a in range(3):
                out[i, a] = x0[i, a]
            continue
        out[i, 0] = x
        out[i, 1] = yy
        out[i, 2] = z
    return out, ok


@njit(cache=True)
def close_pairs(x, r):
    """Pairs ``(a, b)``, ``a < b``, of points closer than ``r`` (``<= r``), by a hash grid
    of cells of side ``8 r`` (a point looks at the neighbouring cell along an axis only
    when it lies within ``r`` of that side)."""
    m = x.shape[0]
    h = 8.0 * r
    q = r / h
    size = 1
    while size < 2 * m:
        size *= 2
    mask = size - 1
    head = np.full(size, -1, np.int64)
    nxt = np.full(m, -1, np.int64)
    cx = np.empty((m, 3), np.int64)
    for i in range(m):
        for a in range(3):
            cx[i, a] = np.int64(np.floor(x[i, a] / h))
    # slots: chains of the points of one cell; head[slot] is the latest point
    for i in range(m):
        hv = (cx[i, 0] * 73856093) ^ (cx[i, 1] * 19349663) ^ (cx[i, 2] * 83492791)
        sl = hv & mask
        while True:
            j = head[sl]
            if j < 0:
                head[sl] = i
                break
            if cx[j, 0] == cx[i, 0] and cx[j, 1] == cx[i, 1] and cx[j, 2] == cx[i, 2]:
                nxt[i] = j
                head[sl] = i
                break
            sl = (sl + 1) & mask
    pa = np.empty(16, np.int64)
    pb = np.empty(16, np.int64)
    npairs = 0
    r2 = r * r
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    for i in range(m):
        for a in range(3):
            fr = x[i, a] / h - cx[i, a]
            lo[a] = -1 if fr <= q else 0
            hi[a] = 1 if fr >= 1.0 - q else 0
        for o0 in range(lo[0], hi[0] + 1):
            for o1 in range(lo[1], hi[1] + 1):
                for o2 in range(lo[2], hi[2] + 1):
                    c0 = cx[i, 0] + o0
                    c1 = cx[i, 1] + o1
                    c2 = cx[i, 2] + o2
                    hv = (c0 * 73856093) ^ (c1 * 19349663) ^ (c2 * 83492791)
                    sl = hv & mask
                    while True:
                        j = head[sl]
                        if j < 0:
                            break
                        if cx[j, 0] == c0 and cx[j, 1] == c1 and cx[j, 2] == c2:
                            while j >= 0:
                                if j > i:
                                    dd = (x[j, 0] - x[i, 0]) ** 2 + \
                                        (x[j, 1] - x[i, 1]) ** 2 + (x[j, 2] - x[i, 2]) ** 2
                                    if dd <= r2:
                                        if npairs == pa.size:
                                            pa2 = np.empty(2 * pa.size, np.int64)
                                            pb2 = np.empty(2 * pa.size, np.int64)
                                            pa2[:npairs] = pa[:npairs]
                                            pb2[:npairs] = pb[:npairs]
                                            pa = pa2
                                            pb = pb2
                                        pa[npairs] = i
                                        pb[npairs] = j
                                        npairs += 1
                                j = nxt[j]
                            break
                        sl = (sl + 1) & mask
    return pa[:npairs].copy(), pb[:npairs].copy()


@njit(cache=True)
def clean_faces(fcnt, node):
    """Remove cyclically repeated nodes of every face; returns the new counts and
    entries."""
    nf = fcnt.size
    cnt = np.zeros(nf, np.int64)
    out = np.empty(node.size, np.int64)
    e = 0
    a = 0
    for f in range(nf):
        L = fcnt[f]
        c = 0
        for k in range(L):
            prev = node[a + L - 1] if k == 0 else node[a + k - 1]
            if node[a + k] != prev:
                out[e] = node[a + k]
                e += 1
                c += 1
        cnt[f] = c
        a += L
    return cnt, out[:e]


@njit(cache=True)
def match_faces(f_cell, f_site, f_label, f_cnt, f_nodes, n, num_cells):
    """Pair the interior face records and order the faces.

    Records ``r`` with ``f_label[r] < n`` lie between site ``f_site[r]`` and site
    ``f_label[r]``; the partner is the record of a cell of site ``f_label[r]`` with label
    ``f_site[r]`` and the same smallest node.  Faces are numbered cell by cell (the cell
    with the lower number, records in their order); returns ``(err, face_rec, face_a,
    face_b, cf_ptr, cf_faces)`` with ``err`` -1, or the record that failed (+ a code in
    ``face_rec[0]``: 1 unmatched, 2 differs)."""
    m = f_cell.size
    ptr = np.empty(m + 1, np.int64)
    ptr[0] = 0
    for r in range(m):
        ptr[r + 1] = ptr[r] + f_cnt[r]
    mn = np.empty(m, np.int64)
    ns = np.empty(m, np.int64)
    for r in range(m):
        a = f_nodes[ptr[r]]
        sm = 0
        for k in range(ptr[r], ptr[r + 1]):
            if f_nodes[k] < a:
                a = f_nodes[k]
            sm += f_nodes[k]
        mn[r] = a
        ns[r] = sm
    # records by site and by cell (stable counting sorts)
    sptr = np.zeros(n + 1, np.int64)
    cptr = np.zeros(num_cells + 1, np.int64)
    for r in range(m):
        sptr[f_site[r] + 1] += 1
        cptr[f_cell[r] + 1] += 1
    for s in range(n):
        sptr[s + 1] += sptr[s]
    for c in range(num_cells):
        cptr[c + 1] += cptr[c]
    srec = np.empty(m, np.int64)
    crec = np.empty(m, np.int64)
    fs = sptr[:-1].copy()
    fc = cptr[:-1].copy()
    for r in range(m):
        srec[fs[f_site[r]]] = r
        fs[f_site[r]] += 1
        crec[fc[f_cell[r]]] = r
        fc[f_cell[r]] += 1
    partner = np.full(m, -1, np.int64)
    err = np.full(1, -1, np.int64)
    code = 0
    for r in range(m):
        j = f_label[r]
        if j >= n:
            continue
        s = f_site[r]
        q = -1
        nfound = 0
        for i in range(sptr[j], sptr[j + 1]):
            x = srec[i]
            if f_label[x] == s and mn[x] == mn[r]:
                q = x
                nfound += 1
        if nfound != 1:
            err[0] = r
            code = 1
            break
        if f_cnt[q] != f_cnt[r] or ns[q] != ns[r]:
            err[0] = r
            code = 2
            break
        partner[r] = q
    face_rec = np.empty(m, np.int64)
    face_a = np.empty(m, np.int64)
    face_b = np.empty(m, np.int64)
    if code:
        face_rec[0] = code
        return err[0], face_rec[:1], face_a[:0], face_b[:0], cptr, crec[:0]
    nfc = 0
    deg = np.zeros(num_cells + 1, np.int64)
    for c in range(num_cells):
        for i in range(cptr[c], cptr[c + 1]):
            r = crec[i]
            q = partner[r]
            if q >= 0:
                cq = f_cell[q]
                if cq < c or (cq == c and q < r):
                    continue
                face_b[nfc] = cq
                deg[cq + 1] += 1
            else:
                face_b[nfc] = -1
            face_rec[nfc] = r
            face_a[nfc] = c
            deg[c + 1] += 1
            nfc += 1
    for c in range(num_cells):
        deg[c + 1] += deg[c]
    cf = np.empty(deg[num_cells], np.int64)
    fill = deg[:-1].copy()
    for f in range(nfc):
        a = face_a[f]
        cf[fill[a]] = f
        fill[a] += 1
        b = face_b[f]
        if b >= 0:
            cf[fill[b]] = f
            fill[b] += 1
    return -1, face_rec[:nfc].copy(), face_a[:nfc].copy(), face_b[:nfc].copy(), deg, cf


@njit(cache=True)
def gather_faces(face_rec, f_cnt, f_nodes, num_nodes):
    """Face node CSR of the faces ``face_rec``, the nodes used renumbered in increasing
    order: returns ``(fptr, fn, old_of_new)``."""
    m = f_cnt.size
    ptr = np.empty(m + 1, np.int64)
    ptr[0] = 0
    for r in range(m):
        ptr[r + 1] = ptr[r] + f_cnt[r]
    nf = face_rec.size
    fptr = np.empty(nf + 1, np.int64)
    fptr[0] = 0
    for f in range(nf):
        fptr[f + 1] = fptr[f] + f_cnt[face_rec[f]]
    fn = np.empty(fptr[nf], np.int64)
    new = np.zeros(num_nodes, np.int64)
    e = 0
    for f in range(nf):
        r = face_rec[f]
        for k in range(ptr[r], ptr[r + 1]):
            fn[e] = f_nodes[k]
            new[f_nodes[k]] = 1
            e += 1
    u = 0
    for v in range(num_nodes):
        if new[v]:
            new[v] = u
            u += 1
        else:
            new[v] = -1
    old = np.empty(u, np.int64)
    for v in range(num_nodes):
        if new[v] >= 0:
            old[new[v]] = v
    for e in range(fn.size):
        fn[e] = new[fn[e]]
    return fptr, fn, old


@njit(cache=True)
def site_boxes(vsite, vx, n):
    """xy bounding box ``(x0, y0, x1, y1)`` of the vertex records of every site (empty:
    inverted)."""
    box = np.empty((n, 4))
    box[:, 0] = np.inf
    box[:, 1] = np.inf
    box[:, 2] = -np.inf
    box[:, 3] = -np.inf
    for r in range(vsite.size):
        s = vsite[r]
        box[s, 0] = min(box[s, 0], vx[r, 0])
        box[s, 1] = min(box[s, 1], vx[r, 1])
        box[s, 2] = max(box[s, 2], vx[r, 0])
        box[s, 3] = max(box[s, 3], vx[r, 1])
    return box


@njit(cache=True)
def remove_edge_nodes(f_cell, f_cnt, f_nodes, num_nodes, num_cells):
    """Drop from the faces of every cell the nodes on fewer than three face entries of
    that cell; returns the new counts and entries."""
    m = f_cnt.size
    ptr = np.empty(m + 1, np.int64)
    ptr[0] = 0
    for r in range(m):
        ptr[r + 1] = ptr[r] + f_cnt[r]
    cptr = np.zeros(num_cells + 1, np.int64)
    for r in range(m):
        cptr[f_cell[r] + 1] += 1
    for c in range(num_cells):
        cptr[c + 1] += cptr[c]
    crec = np.empty(m, np.int64)
    fill = cptr[:-1].copy()
    for r in range(m):
        crec[fill[f_cell[r]]] = r
        fill[f_cell[r]] += 1
    cnt = np.zeros(num_nodes, np.int64)
    keep = np.zeros(f_nodes.size, np.bool_)
    for c in range(num_cells):
        for i in range(cptr[c], cptr[c + 1]):
            r = crec[i]
            for k in range(ptr[r], ptr[r + 1]):
                cnt[f_nodes[k]] += 1
        for i in range(cptr[c], cptr[c + 1]):
            r = crec[i]
            for k in range(ptr[r], ptr[r + 1]):
                keep[k] = cnt[f_nodes[k]] >= 3
        for i in range(cptr[c], cptr[c + 1]):
            r = crec[i]
            for k in range(ptr[r], ptr[r + 1]):
                cnt[f_nodes[k]] = 0
    new_cnt = np.zeros(m, np.int64)
    out = np.empty(f_nodes.size, np.int64)
    e = 0
    for r in range(m):
        for k in range(ptr[r], ptr[r + 1]):
            if keep[k]:
                out[e] = f_nodes[k]
                e += 1
                new_cnt[r] += 1
    return new_cnt, out[:e].copy()


@njit(cache=True)
def merge_records(drop, vx, vg, vitem, fl, fitem, fcnt, fv, pvx, pvg, pvitem, pfl, pfitem,
                  pfcnt, pfv):
    """The records of the items not in ``drop`` followed by the records ``p*`` (their
    face entries shifted behind the kept vertices)."""
    nv = 0
    for r in range(vitem.size):
        if not drop[vitem[r]]:
            nv += 1
    nf = 0
    ne = 0
    for f in range(fitem.size):
        if not drop[fitem[f]]:
            nf += 1
            ne += fcnt[f]
    mv = nv + pvitem.size
    mf = nf + pfitem.size
    me = ne + pfv.size
    ox = np.empty((mv, 3))
    og = np.empty((mv, 3), vg.dtype)
    oi = np.empty(mv, np.int64)
    ofl = np.empty(mf, np.int64)
    ofi = np.empty(mf, np.int64)
    ofc = np.empty(mf, np.int64)
    ofv = np.empty(me, np.int64)
    new = np.empty(vitem.size, np.int64)
    k = 0
    for r in range(vitem.size):
        if not drop[vitem[r]]:
            new[r] = k
            for a in range(3):
                ox[k, a] = vx[r, a]
                og[k, a] = vg[r, a]
            oi[k] = vitem[r]
            k += 1
    for r in range(pvitem.size):
        for a in range(3):
            ox[k, a] = pvx[r, a]
            og[k, a] = pvg[r, a]
        oi[k] = pvitem[r]
        k += 1
    k = 0
    e = 0
    a0 = 0
    for f in range(fitem.size):
        c = fcnt[f]
        if not drop[fitem[f]]:
            ofl[k] = fl[f]
            ofi[k] = fitem[f]
            ofc[k] = c
            for j in range(c):
                ofv[e] = new[fv[a0 + j]]
                e += 1
            k += 1
        a0 += c
    for f in range(pfitem.size):
        ofl[k] = pfl[f]
        ofi[k] = pfitem[f]
        ofc[k] = pfcnt[f]
        k += 1
    for j in range(pfv.size):
        ofv[e] = pfv[j] + nv
        e += 1
    return ox, og, oi, ofl, ofi, ofc, ofv


@njit(cache=True)
def lid_sites(fl, fsite, n, hull_seg):
    """Sites with a face on a hull plane ``p`` (label ``n + p``) whose ``hull_seg`` is
    negative (a lid, or a plane along several polygon edges)."""
    cand = np.zeros(n, np.bool_)
    nh = hull_seg.size
    for f in range(fl.size):
        p = fl[f] - n
        if p >= 0 and p < nh and hull_seg[p] < 0:
            cand[fsite[f]] = True
    return cand
