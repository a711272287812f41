"""The people detector's compiled search (clusterhead.core.people; docs/math-people.md section 9).

One frame: the cost of a set of occupied floor cells against every reporting camera's runs, and the
search that lowers it: a lazy greedy that adds the cell of most negative cost change, then passes
of moves (take each person out, put it back on the best free cell within a radius, or leave it
out) and adds. Everything here is numba-compiled and calls nothing outside this file (numba's
cache checks only the caller's file).

The tables (`Tables`, one array per field, (C, G): C cameras, G cells) are the grid's projection,
computed once per scene by clusterhead.core.people; per frame the caller passes the foreground
bins, the run of each bin and the runs' (left, right, bottom) pixels.
"""

from __future__ import annotations

import numba
import numpy as np

# The weights vector's entries (DetectorConfig, converted to per-bin and per-person units).
BACKGROUND, UNEXPLAINED, FOOT, FOOT_TOL, FOOT_CAP, EDGE, EDGE_TOL, EDGE_CAP, PERSON, SEPARATION, MOVE_RADIUS, \
    PASSES = range(12)
N_WEIGHTS = 12
_NONE = 1e18  # "no person in this run yet"


@numba.njit(cache=True, nogil=True)
def _prefix(fg, cov_core, cov_outer, open_fg, open_bg, c):
    """Prefix counts of camera c's foreground bins no silhouette covers and background bins no core covers."""
    a = 0
    b = 0
    open_fg[c, 0] = 0
    open_bg[c, 0] = 0
    for i in range(fg.shape[1]):
        if fg[c, i] and cov_outer[c, i] == 0:
            a += 1
        if (not fg[c, i]) and cov_core[c, i] == 0:
            b += 1
        open_fg[c, i + 1] = a
        open_bg[c, i + 1] = b


@numba.njit(cache=True, nogil=True)
def _capped_square(residual, scale, cap):
    v = (residual / scale) ** 2
    return v if v < cap else cap


@numba.njit(cache=True, nogil=True)
def _run_state(members, n, active, cell_run, foot, height_px, left, right, w, st):
    """Per camera and run: the lowest foot row of the people in it and the leftmost and rightmost
    silhouette edges, each with its tolerance: st[c, r] = (foot, scale, left, scale, right, scale)."""
    for c in range(st.shape[0]):
        for r in range(st.shape[1]):
            st[c, r, 0] = -_NONE
            st[c, r, 2] = _NONE
            st[c, r, 4] = -_NONE
    for i in range(n):
        g = members[i]
        for c in range(st.shape[0]):
            r = cell_run[c, g]
            if not active[c] or r < 0:
                continue
            if foot[c, g] > st[c, r, 0]:
                st[c, r, 0] = foot[c, g]
                st[c, r, 1] = max(w[FOOT_TOL] * height_px[c, g], 2.0)
            scale = max(w[EDGE_TOL] * (right[c, g] - left[c, g]), 2.0)
            if left[c, g] < st[c, r, 2]:
                st[c, r, 2] = left[c, g]
                st[c, r, 3] = scale
            if right[c, g] > st[c, r, 4]:
                st[c, r, 4] = right[c, g]
                st[c, r, 5] = scale


@numba.njit(cache=True, nogil=True)
def _delta(g, active, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen, cell_run, runs, foot, height_px,
           left, right, st, bonus, w):
    """The cost change of putting a person on cell g (negative: it explains the runs)."""
    total = w[PERSON] - bonus[g]
    for c in range(open_fg.shape[0]):
        if not active[c] or not seen[c, g]:
            continue
        new_bg = open_bg[c, hi_core[c, g]] - open_bg[c, lo_core[c, g]]
        new_fg = open_fg[c, hi_outer[c, g]] - open_fg[c, lo_outer[c, g]]
        total += w[BACKGROUND] * new_bg - w[UNEXPLAINED] * new_fg
        r = cell_run[c, g]
        if r < 0:
            continue
        bottom = runs[c, r, 2]
        f = foot[c, g]
        if bottom == bottom and f > st[c, r, 0]:  # known bottom row, and this person would be the lowest
            scale = max(w[FOOT_TOL] * height_px[c, g], 2.0)
            old = w[FOOT_CAP]
            if st[c, r, 0] > -_NONE:
                old = _capped_square(bottom - st[c, r, 0], st[c, r, 1], w[FOOT_CAP])
            total += w[FOOT] * (_capped_square(bottom - f, scale, w[FOOT_CAP]) - old)
        if w[EDGE] > 0.0:
            scale = max(w[EDGE_TOL] * (right[c, g] - left[c, g]), 2.0)
            if left[c, g] < st[c, r, 2]:
                old = w[EDGE_CAP] if st[c, r, 2] >= _NONE else _capped_square(runs[c, r, 0] - st[c, r, 2], st[c, r, 3],
                                                                              w[EDGE_CAP])
                total += w[EDGE] * (_capped_square(runs[c, r, 0] - left[c, g], scale, w[EDGE_CAP]) - old)
            if right[c, g] > st[c, r, 4]:
                old = w[EDGE_CAP] if st[c, r, 4] <= -_NONE else _capped_square(runs[c, r, 1] - st[c, r, 4], st[c, r, 5],
                                                                               w[EDGE_CAP])
                total += w[EDGE] * (_capped_square(runs[c, r, 1] - right[c, g], scale, w[EDGE_CAP]) - old)
    return total


@numba.njit(cache=True, nogil=True)
def _apply(g, sign, active, fg, cov_core, cov_outer, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen):
    """Add (sign 1) or remove (−1) cell g's silhouettes from the coverage counts."""
    for c in range(fg.shape[0]):
        if not active[c] or not seen[c, g]:
            continue
        for b in range(lo_core[c, g], hi_core[c, g]):
            cov_core[c, b] += sign
        for b in range(lo_outer[c, g], hi_outer[c, g]):
            cov_outer[c, b] += sign
        _prefix(fg, cov_core, cov_outer, open_fg, open_bg, c)


@numba.njit(cache=True, nogil=True)
def _within(cells, a, b, d):
    dx = cells[a, 0] - cells[b, 0]
    dy = cells[a, 1] - cells[b, 1]
    return dx * dx + dy * dy < d * d


@numba.njit(cache=True, nogil=True)
def _free(cells, h, members, n, d):
    for j in range(n):
        if _within(cells, h, members[j], d):
            return False
    return True


@numba.njit(cache=True, nogil=True)
def candidates(fg, run_of_bin, active, col, seen, cell_run):
    """Cells inside the visual hull's centre lines: seen by a reporting camera, and on a foreground
    bin in every reporting camera that sees them. Fills `cell_run` (the run under each cell's centre)."""
    C, G = col.shape
    ok = np.ones(G, np.bool_)
    any_seen = np.zeros(G, np.bool_)
    for c in range(C):  # camera by camera: each table row is read in order
        for g in range(G):
            cell_run[c, g] = -1
            if not active[c] or not seen[c, g] or not ok[g]:
                continue
            j = run_of_bin[c, col[c, g]]
            if j < 0:
                ok[g] = False
            else:
                cell_run[c, g] = j
                any_seen[g] = True
    return np.flatnonzero(ok & any_seen)


@numba.njit(cache=True, nogil=True)
def prior_bonus(cell_of, nx, ny, x0, y0, step, cells, means, inv_covs, halves, gains, out):
    """out[g] = max over priors of gains[p] · exp(−½ Mahalanobis²) within each prior's 3-sigma box."""
    for p in range(means.shape[0]):
        i0 = max(0, int((means[p, 0] - halves[p, 0] - x0) / step))
        i1 = min(nx, int((means[p, 0] + halves[p, 0] - x0) / step) + 2)
        j0 = max(0, int((means[p, 1] - halves[p, 1] - y0) / step))
        j1 = min(ny, int((means[p, 1] + halves[p, 1] - y0) / step) + 2)
        a, b, d = inv_covs[p, 0, 0], inv_covs[p, 0, 1] + inv_covs[p, 1, 0], inv_covs[p, 1, 1]
        for i in range(i0, i1):
            for j in range(j0, j1):
                g = cell_of[i * ny + j]
                if g < 0:
                    continue
                dx = cells[g, 0] - means[p, 0]
                dy = cells[g, 1] - means[p, 1]
                v = gains[p] * np.exp(-0.5 * (a * dx * dx + b * dx * dy + d * dy * dy))
                if v > out[g]:
                    out[g] = v


@numba.njit(cache=True, nogil=True)
def _heap_push(keys, vals, size, key, val):
    """Push (key, val) on the binary min-heap held in keys[:size], vals[:size]; returns the new size."""
    i = size
    keys[i] = key
    vals[i] = val
    while i > 0:
        parent = (i - 1) // 2
        if keys[parent] <= keys[i]:
            break
        keys[parent], keys[i] = keys[i], keys[parent]
        vals[parent], vals[i] = vals[i], vals[parent]
        i = parent
    return size + 1


@numba.njit(cache=True, nogil=True)
def _heap_pop(keys, vals, size):
    """Remove the least key; returns (key, val, new size)."""
    key, val = keys[0], vals[0]
    size -= 1
    keys[0] = keys[size]
    vals[0] = vals[size]
    i = 0
    while True:
        a, b, m = 2 * i + 1, 2 * i + 2, i
        if a < size and keys[a] < keys[m]:
            m = a
        if b < size and keys[b] < keys[m]:
            m = b
        if m == i:
            break
        keys[m], keys[i] = keys[i], keys[m]
        vals[m], vals[i] = vals[i], vals[m]
        i = m
    return key, val, size


@numba.njit(cache=True, nogil=True)
def _negative_heap(gains):
    """A min-heap of the negative gains, each with its rank among them (its index in `cand`)."""
    keys = np.empty(len(gains) + 1)
    vals = np.empty(len(gains) + 1, np.int64)
    size = 0
    j = 0
    for k in range(len(gains)):
        if gains[k] < 0.0:
            size = _heap_push(keys, vals, size, gains[k], j)
            j += 1
    return keys, vals, size


@numba.njit(cache=True, nogil=True)
def solve(fg, run_of_bin, runs, active, lo_core, hi_core, lo_outer, hi_outer, col, seen, foot, height_px, left, right,
          cells, bonus, w, max_people):
    """The occupied cells (indices) of one frame: lazy greedy, then `w[PASSES]` passes of moves;
    and each one's evidence (the cost its removal would add)."""
    C, B = fg.shape
    G = col.shape[1]
    cov_core = np.zeros((C, B), np.int32)
    cov_outer = np.zeros((C, B), np.int32)
    open_fg = np.zeros((C, B + 1), np.int64)
    open_bg = np.zeros((C, B + 1), np.int64)
    for c in range(C):
        _prefix(fg, cov_core, cov_outer, open_fg, open_bg, c)
    cell_run = np.empty((C, G), np.int64)
    pool = candidates(fg, run_of_bin, active, col, seen, cell_run)
    st = np.zeros((C, runs.shape[1], 6))
    members = np.empty(max_people, np.int64)
    n = 0
    _run_state(members, n, active, cell_run, foot, height_px, left, right, w, st)
    gains = np.empty(len(pool))
    for k in range(len(pool)):
        gains[k] = _delta(pool[k], active, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen, cell_run,
                          runs, foot, height_px, left, right, st, bonus, w)
    cand = pool[gains < 0.0]
    # lazy greedy (docs/math-people.md section 9, approximation ii): a min-heap of stale gains, each taken
    # as a lower bound of the gain now; the least is refreshed until it is fresh, then taken
    keys, vals, size = _negative_heap(gains)
    stamp = np.full(len(cand), -1, np.int64)
    alive = np.ones(len(cand), np.bool_)
    sep = w[SEPARATION]
    while n < max_people and size > 0:
        key, k, size = _heap_pop(keys, vals, size)
        if key >= 0.0:
            break  # the least gain no longer pays
        if not alive[k]:
            continue
        if stamp[k] != n:  # stale: refresh and put back
            stamp[k] = n
            size = _heap_push(keys, vals, size, _delta(cand[k], active, open_fg, open_bg, lo_core, hi_core, lo_outer,
                                                       hi_outer, seen, cell_run, runs, foot, height_px, left, right,
                                                       st, bonus, w), k)
            continue
        g = cand[k]
        members[n] = g
        n += 1
        _apply(g, 1, active, fg, cov_core, cov_outer, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen)
        _run_state(members, n, active, cell_run, foot, height_px, left, right, w, st)
        for j in range(len(cand)):
            if alive[j] and _within(cells, cand[j], g, sep):
                alive[j] = False
    for _ in range(int(w[PASSES])):
        n, changed = _moves(members, n, cand, active, fg, cov_core, cov_outer, open_fg, open_bg, lo_core, hi_core,
                            lo_outer, hi_outer, seen, cell_run, runs, foot, height_px, left, right, st, cells, bonus, w,
                            max_people)
        if not changed:
            break
    evidence = _evidence(members, n, active, fg, cov_core, cov_outer, open_fg, open_bg, lo_core, hi_core, lo_outer,
                         hi_outer, seen, cell_run, runs, foot, height_px, left, right, st, bonus, w)
    return members[:n].copy(), evidence


@numba.njit(cache=True, nogil=True)
def _evidence(members, n, active, fg, cov_core, cov_outer, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer,
              seen, cell_run, runs, foot, height_px, left, right, st, bonus, w):
    """Per person: what the cost would rise by if it were taken out, the others kept (its evidence)."""
    out = np.empty(n)
    for i in range(n):
        g = members[i]
        members[i] = members[n - 1]
        _apply(g, -1, active, fg, cov_core, cov_outer, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen)
        _run_state(members, n - 1, active, cell_run, foot, height_px, left, right, w, st)
        out[i] = -_delta(g, active, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen, cell_run, runs, foot,
                         height_px, left, right, st, bonus, w)
        members[n - 1] = members[i]
        members[i] = g
        _apply(g, 1, active, fg, cov_core, cov_outer, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen)
    return out


@numba.njit(cache=True, nogil=True)
def _moves(members, n, cand, active, fg, cov_core, cov_outer, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer,
           seen, cell_run, runs, foot, height_px, left, right, st, cells, bonus, w, max_people):
    """One pass: each person taken out and put back on the best free cell within MOVE_RADIUS (or
    left out when no cell pays), then the greedy adds again. Returns (n, whether anything changed)."""
    sep, reach = w[SEPARATION], w[MOVE_RADIUS]
    changed = False
    i = 0
    while i < n:
        g = members[i]
        members[i] = members[n - 1]
        n -= 1
        _apply(g, -1, active, fg, cov_core, cov_outer, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen)
        _run_state(members, n, active, cell_run, foot, height_px, left, right, w, st)
        best = g
        value = _delta(g, active, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen, cell_run, runs, foot,
                       height_px, left, right, st, bonus, w)
        for k in range(len(cand)):
            h = cand[k]
            if h == g or not _within(cells, h, g, reach) or not _free(cells, h, members, n, sep):
                continue
            v = _delta(h, active, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen, cell_run, runs, foot,
                       height_px, left, right, st, bonus, w)
            if v < value - 1e-9:
                value = v
                best = h
        if value < 0.0:
            changed = changed or best != g
            members[n] = members[i]
            members[i] = best
            n += 1
            _apply(best, 1, active, fg, cov_core, cov_outer, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer,
                   seen)
            _run_state(members, n, active, cell_run, foot, height_px, left, right, w, st)
            i += 1
        else:
            changed = True  # left out; members[i] now holds the former last person: look at it next
    while n < max_people:
        best = -1
        value = 0.0
        for k in range(len(cand)):
            h = cand[k]
            if not _free(cells, h, members, n, sep):
                continue
            v = _delta(h, active, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen, cell_run, runs, foot,
                       height_px, left, right, st, bonus, w)
            if v < value:
                value = v
                best = h
        if best < 0:
            break
        changed = True
        members[n] = best
        n += 1
        _apply(best, 1, active, fg, cov_core, cov_outer, open_fg, open_bg, lo_core, hi_core, lo_outer, hi_outer, seen)
        _run_state(members, n, active, cell_run, foot, height_px, left, right, w, st)
    return n, changed
