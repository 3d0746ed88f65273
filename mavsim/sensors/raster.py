"""Compiled rasteriser core: near-plane clipping, projection, painter's order, scanline fill,
per-pixel depth and fog, and pedestrian visibility counts, in one numba call per frame.

Input is a *polygon soup* in camera coordinates (x right, y down, z forward, metres) built with
numpy by ``renderer.py``. Pixel centres sit at integer coordinates; a pixel is covered when its
centre lies inside the polygon (even-odd rule, half-open spans), so adjacent polygons never
double-cover or leave gaps.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

NEAR_M = 0.5
SKY_DEPTH_M = 1.0e5
COORD_LIMIT_PX = 1.0e5


@njit(cache=True, nogil=True)
def clip_project_one(verts, a0, a1, f, cx, cy, near, out_uv, w):
    """Clip polygon verts[a0:a1] (camera coordinates) against z = near (Sutherland-Hodgman) and
    project it into out_uv from row ``w``; returns the next free row (``w`` if nothing is left)."""
    w0 = w
    m = a1 - a0
    for k in range(m):
        ax, ay, az = verts[a0 + k, 0], verts[a0 + k, 1], verts[a0 + k, 2]
        j = a0 + (k + 1) % m
        bx, by, bz = verts[j, 0], verts[j, 1], verts[j, 2]
        ina = az > near
        inb = bz > near
        if ina:
            out_uv[w, 0] = min(max(f * ax / az + cx, -COORD_LIMIT_PX), COORD_LIMIT_PX)
            out_uv[w, 1] = min(max(f * ay / az + cy, -COORD_LIMIT_PX), COORD_LIMIT_PX)
            w += 1
        if ina != inb:
            t = (near - az) / (bz - az)
            ix, iy = ax + (bx - ax) * t, ay + (by - ay) * t
            out_uv[w, 0] = min(max(f * ix / near + cx, -COORD_LIMIT_PX), COORD_LIMIT_PX)
            out_uv[w, 1] = min(max(f * iy / near + cy, -COORD_LIMIT_PX), COORD_LIMIT_PX)
            w += 1
    if w - w0 < 3:
        return w0
    return w


MAX_SPANS_PER_ROW = 64


@njit(cache=True, nogil=True)
def poly_spans(uv, s, e, h, w, ox, oy, xs, spans):
    """Scanline spans (row, x_begin, x_end) of polygon rows uv[s:e] clipped to an h x w buffer
    at offset (ox, oy): pixel centres inside the polygon (even-odd rule, half-open); returns count.

    Each edge deposits its crossings into the rows it spans (``xs`` is an (h, K) scratch with
    K = MAX_SPANS_PER_ROW crossings per row), so the cost is the number of crossings, not
    rows x edges.
    """
    m = e - s
    if m < 3:
        return 0
    vmin, vmax = 1e30, -1e30
    for k in range(s, e):
        vmin = min(vmin, uv[k, 1])
        vmax = max(vmax, uv[k, 1])
    y0 = max(int(math.ceil(vmin)) - oy, 0)
    y1 = min(int(math.ceil(vmax)) - oy, h)  # exclusive
    if y1 <= y0:
        return 0
    kmax = xs.shape[1]
    ncross = np.zeros(y1 - y0, np.int64)
    for k in range(m):
        ax, ay = uv[s + k, 0], uv[s + k, 1]
        j = s + (k + 1) % m
        bx, by = uv[j, 0], uv[j, 1]
        if ay == by:
            continue
        lo, hi = (ay, by) if ay < by else (by, ay)
        r0 = max(int(math.ceil(lo)) - oy, y0)
        r1 = min(int(math.ceil(hi)) - oy, y1)
        slope = (bx - ax) / (by - ay)
        for r in range(r0, r1):
            c = ncross[r - y0]
            if c < kmax:
                xs[r, c] = ax + (r + oy - ay) * slope
                ncross[r - y0] = c + 1
    cap = spans.shape[0]
    count = 0
    for r in range(y0, y1):
        n = ncross[r - y0]
        for i in range(1, n):  # insertion sort of the crossings
            v = xs[r, i]
            j = i - 1
            while j >= 0 and xs[r, j] > v:
                xs[r, j + 1] = xs[r, j]
                j -= 1
            xs[r, j + 1] = v
        for i in range(0, n - 1, 2):
            xa = max(int(math.ceil(xs[r, i])) - ox, 0)
            xb = min(int(math.ceil(xs[r, i + 1])) - ox, w)
            if xb > xa and count < cap:
                spans[count, 0] = r
                spans[count, 1] = xa
                spans[count, 2] = xb
                count += 1
    return count


@njit(cache=True, nogil=True)
def fill_poly(buf, uv, s, e, value, ox, oy, xs, spans):
    """Fill polygon rows uv[s:e] with ``value`` into ``buf`` (offset ox, oy); returns pixels set."""
    h, w = buf.shape
    n = poly_spans(uv, s, e, h, w, ox, oy, xs, spans)
    count = 0
    for i in range(n):
        y, xa, xb = spans[i, 0], spans[i, 1], spans[i, 2]
        for x in range(xa, xb):
            buf[y, x] = value
        count += xb - xa
    return count


@njit(cache=True, nogil=True)
def fill_surface(
    ids,
    albedo,
    depth,
    trans,
    uv,
    s,
    e,
    lid,
    rgb,
    pl,
    planar,
    xn,
    yn,
    ray,
    t_lut,
    lut_per_m,
    xs,
    spans,
):
    """Paint a surface: id and albedo, and for object surfaces (``planar``) the per-pixel depth
    ``|ray| / (A xn + B yn + C)`` and fog transmission from the interpolated exp table."""
    h, w = ids.shape
    n = poly_spans(uv, s, e, h, w, 0, 0, xs, spans)
    inv_min = 1.0 / SKY_DEPTH_M
    last = t_lut.shape[0] - 2
    r, g, b = rgb[0], rgb[1], rgb[2]
    for i in range(n):
        y, xa, xb = spans[i, 0], spans[i, 1], spans[i, 2]
        yv = yn[y]
        for x in range(xa, xb):
            ids[y, x] = lid
            albedo[y, x, 0] = r
            albedo[y, x, 1] = g
            albedo[y, x, 2] = b
        if planar:
            for x in range(xa, xb):
                inv = max(pl[0] * xn[x] + pl[1] * yv + pl[2], inv_min)
                d = ray[y, x] / inv
                depth[y, x] = d
                q = min(d * lut_per_m, last + 0.999)
                k = int(q)
                trans[y, x] = np.float32(t_lut[k] + (t_lut[k + 1] - t_lut[k]) * (q - k))


@njit(cache=True, nogil=True)
def newell_plane(verts, s, e):
    """Plane of a 3D polygon (Newell's normal n, offset d = n . centroid) as (A, B, C, d) with
    1/z = A xn + B yn + C; d < 0 when the camera (origin) is on the side the normal points to."""
    nx = ny = nz = 0.0
    px = py = pz = 0.0
    m = e - s
    for k in range(m):
        ax, ay, az = verts[s + k, 0], verts[s + k, 1], verts[s + k, 2]
        j = s + (k + 1) % m
        bx, by, bz = verts[j, 0], verts[j, 1], verts[j, 2]
        nx += (ay - by) * (az + bz)
        ny += (az - bz) * (ax + bx)
        nz += (ax - bx) * (ay + by)
        px += ax
        py += ay
        pz += az
    d = (nx * px + ny * py + nz * pz) / m
    dd = d if abs(d) > 1e-12 else 1e-12
    return nx / dd, ny / dd, nz / dd, d


@njit(cache=True, nogil=True)
def painter_order(rect, bbox, valid, cam_s, cam_l):
    """Back-to-front order of road-aligned footprints (s0, s1, l0, l1) seen from the camera.

    Two disjoint footprints are ordered by a line separating them in road coordinates: the one
    on the camera's side cannot be hidden by the other and is drawn later. Only pairs whose
    screen boxes overlap are constrained; overlapping footprints fall back to distance, and a
    cycle (possible on curved roads) releases the farthest waiting object.
    """
    n = rect.shape[0]
    dist = np.empty(n)
    for i in range(n):
        ds = max(0.0, max(rect[i, 0] - cam_s, cam_s - rect[i, 1]))
        dl = max(0.0, max(rect[i, 2] - cam_l, cam_l - rect[i, 3]))
        cs = 0.5 * (rect[i, 0] + rect[i, 1]) - cam_s
        cl = 0.5 * (rect[i, 2] + rect[i, 3]) - cam_l
        dist[i] = math.sqrt(ds * ds + dl * dl) + 1e-3 * math.sqrt(cs * cs + cl * cl)
    pending = np.zeros(n, np.int64)
    front = np.zeros((n, n), np.bool_)  # front[i, j]: i hides j, j drawn first
    for i in range(n):
        if not valid[i]:
            continue
        for j in range(i + 1, n):
            if not valid[j]:
                continue
            if (
                bbox[i, 0] > bbox[j, 2]
                or bbox[j, 0] > bbox[i, 2]
                or bbox[i, 1] > bbox[j, 3]
                or bbox[j, 1] > bbox[i, 3]
            ):
                continue
            s_sep = 0
            fs = False
            if rect[i, 1] <= rect[j, 0]:
                s_sep = 1
                fs = cam_s < 0.5 * (rect[i, 1] + rect[j, 0])
            elif rect[j, 1] <= rect[i, 0]:
                s_sep = 1
                fs = cam_s > 0.5 * (rect[j, 1] + rect[i, 0])
            l_sep = 0
            fl = False
            if rect[i, 3] <= rect[j, 2]:
                l_sep = 1
                fl = cam_l < 0.5 * (rect[i, 3] + rect[j, 2])
            elif rect[j, 3] <= rect[i, 2]:
                l_sep = 1
                fl = cam_l > 0.5 * (rect[j, 3] + rect[i, 2])
            if s_sep and l_sep:
                if fs != fl:
                    continue  # both lines separate but disagree: no overlap on screen
                i_front = fs
            elif s_sep:
                i_front = fs
            elif l_sep:
                i_front = fl
            else:
                i_front = dist[i] < dist[j]
            if i_front:
                front[i, j] = True
                pending[i] += 1
            else:
                front[j, i] = True
                pending[j] += 1
    order = np.empty(n, np.int64)
    done = np.zeros(n, np.bool_)
    for step in range(n):
        best, best_d, fallback, fallback_d = -1, -1.0, -1, -1.0
        for k in range(n):
            if done[k]:
                continue
            if pending[k] == 0 and dist[k] > best_d:
                best, best_d = k, dist[k]
            if dist[k] > fallback_d:
                fallback, fallback_d = k, dist[k]
        if best < 0:
            best = fallback
        done[best] = True
        order[step] = best
        for i in range(n):
            if front[i, best]:
                pending[i] -= 1
    return order


@njit(cache=True, fastmath=True, nogil=True)
def shade(albedo, trans, grain, airlight, ids, img):
    """Koschmieder fog per pixel: I = J t + A (1 - t), with J the albedo times surface grain
    (none on the sky: surface id 0).

    Flat float32 loops so that LLVM vectorises them.
    """
    n = trans.size
    a = albedo.reshape(3 * n)
    o = img.reshape(3 * n)
    t_ = trans.reshape(n)
    g_ = grain.reshape(n)
    s_ = ids.reshape(n)
    lo, hi = np.float32(0.0), np.float32(255.0)
    half = np.float32(0.5)
    one = np.float32(1.0)
    for i in range(n):
        t = t_[i]
        base = airlight - airlight * t + half
        g = (g_[i] if s_[i] != 0 else one) * t
        o[3 * i] = np.uint8(min(max(base + np.float32(a[3 * i]) * g, lo), hi))
        o[3 * i + 1] = np.uint8(min(max(base + np.float32(a[3 * i + 1]) * g, lo), hi))
        o[3 * i + 2] = np.uint8(min(max(base + np.float32(a[3 * i + 2]) * g, lo), hi))


@njit(cache=True, nogil=True)
def render_frame(
    verts_w,
    start,
    poly_surface,
    poly_obj,
    poly_cull,
    surf_color,
    obj_rect,
    obj_active,
    obj_ped,
    rot,
    origin,
    cam_s,
    cam_l,
    ground_verts,
    ground_start,
    ground_ids,
    plane,
    color,
    owner,
    first_object_id,
    base_ids,
    base_albedo,
    xn,
    yn,
    ray,
    ground_depth,
    ground_t,
    t_lut,
    lut_per_m,
    f,
    cx,
    cy,
    airlight,
    grain,
    daylight,
    ids,
    depth,
    img,
    obj_bbox,
    obj_live,
    ped_total,
    ped_seen,
):
    """Rasterise one camera frame from a world snapshot; returns the size of the id space.

    Surface ids: [0, first_object_id) are sky and ground (``color`` gives their albedo), and
    snapshot surface k has id first_object_id + k, so ``ids`` must be wide enough (uint16).

    ``plane`` holds the ground planes on entry and receives the drawn surfaces' planes; ``owner``
    (size first_object_id + number of surfaces) receives each drawn surface's object.
    ``obj_bbox`` gets each drawn object's screen box over its clipped projection (x2 < x1 when
    not drawn); ``ped_total``/``ped_seen`` the figure's pixel
    count (in or out of the image) and how many of them are visible, for pedestrians whose figure
    reaches the image (others keep the caller's values, -1 by convention); ``obj_live`` marks
    the objects whose screen box reaches the image.
    """
    n_obj = obj_rect.shape[0]
    npoly = start.shape[0] - 1
    # 1. camera coordinates of active polygons, back-face culling, planes
    cam = np.empty_like(verts_w)
    enabled = np.zeros(npoly, np.bool_)
    pplane = np.empty((npoly, 3))
    for k in range(npoly):
        if not obj_active[poly_obj[k]]:
            continue
        for r in range(start[k], start[k + 1]):
            dx = verts_w[r, 0] - origin[0]
            dy = verts_w[r, 1] - origin[1]
            dz = verts_w[r, 2] - origin[2]
            cam[r, 0] = rot[0, 0] * dx + rot[0, 1] * dy + rot[0, 2] * dz
            cam[r, 1] = rot[1, 0] * dx + rot[1, 1] * dy + rot[1, 2] * dz
            cam[r, 2] = rot[2, 0] * dx + rot[2, 1] * dy + rot[2, 2] * dz
        a, b, c, d = newell_plane(cam, start[k], start[k + 1])
        if poly_cull[k] and d >= 0.0:
            continue  # faces away from the camera
        pplane[k, 0], pplane[k, 1], pplane[k, 2] = a, b, c
        enabled[k] = True
    # 2. clip and project
    nv = verts_w.shape[0]
    uv = np.empty((2 * nv + 2 * npoly + 2, 2))
    ustart = np.zeros(npoly + 1, np.int64)
    wpos = 0
    for k in range(npoly):
        ustart[k] = wpos
        if enabled[k]:
            wpos = clip_project_one(cam, start[k], start[k + 1], f, cx, cy, NEAR_M, uv, wpos)
    ustart[npoly] = wpos
    # 3. objects: polygon ranges, screen boxes
    obj_start = np.full(n_obj + 1, npoly, np.int64)
    for k in range(npoly - 1, -1, -1):
        obj_start[poly_obj[k]] = k
    for o in range(n_obj - 1, -1, -1):
        if obj_start[o] > obj_start[o + 1]:
            obj_start[o] = obj_start[o + 1]
    live = np.empty(n_obj, np.int64)
    n_live = 0
    for o in range(n_obj):
        x1, y1, x2, y2 = 1e30, 1e30, -1e30, -1e30
        if obj_active[o]:
            for k in range(obj_start[o], obj_start[o + 1]):
                for r in range(ustart[k], ustart[k + 1]):
                    x1 = min(x1, uv[r, 0])
                    y1 = min(y1, uv[r, 1])
                    x2 = max(x2, uv[r, 0])
                    y2 = max(y2, uv[r, 1])
        obj_bbox[o, 0], obj_bbox[o, 1], obj_bbox[o, 2], obj_bbox[o, 3] = x1, y1, x2, y2
        hh, ww = ids.shape
        if x2 >= x1 and x2 >= 0 and y2 >= 0 and x1 <= ww - 1 and y1 <= hh - 1:
            live[n_live] = o
            n_live += 1
            obj_live[o] = True
    live = live[:n_live]
    rects = np.empty((n_live, 4))
    boxes = np.empty((n_live, 4))
    valid = np.ones(n_live, np.bool_)
    for i in range(n_live):
        rects[i] = obj_rect[live[i]]
        boxes[i] = obj_bbox[live[i]]
    order = painter_order(rects, boxes, valid, cam_s, cam_l)
    # 4. fill: ground first, then objects back to front, assigning frame-local surface ids
    hh, ww = ids.shape
    ids[:, :] = base_ids
    albedo = base_albedo.copy()
    depth[:, :] = ground_depth
    trans = ground_t.copy()
    gnv = ground_verts.shape[0]
    guv = np.empty((2 * gnv + 2 * ground_ids.shape[0] + 2, 2))
    xs = np.empty((max(hh, 1), MAX_SPANS_PER_ROW))
    spans = np.empty((hh * MAX_SPANS_PER_ROW, 3), np.int64)
    rgb = np.empty(3, np.uint8)
    for g in range(ground_ids.shape[0]):
        e = clip_project_one(
            ground_verts, ground_start[g], ground_start[g + 1], f, cx, cy, NEAR_M, guv, 0
        )
        gid = ground_ids[g]
        for c in range(3):
            rgb[c] = np.uint8(color[gid, c])
        fill_surface(
            ids,
            albedo,
            depth,
            trans,
            guv,
            0,
            e,
            gid,
            rgb,
            plane[gid],
            False,
            xn,
            yn,
            ray,
            t_lut,
            lut_per_m,
            xs,
            spans,
        )
    for i in order:
        o = live[i]
        for k in range(obj_start[o], obj_start[o + 1]):
            if not enabled[k] or ustart[k + 1] - ustart[k] < 3:
                continue
            sidx = poly_surface[k]
            lid = first_object_id + sidx  # one id per snapshot surface: no budget to run out of
            plane[lid, 0], plane[lid, 1], plane[lid, 2] = pplane[k, 0], pplane[k, 1], pplane[k, 2]
            owner[lid] = o
            for c in range(3):
                rgb[c] = np.uint8(min(surf_color[sidx, c] * daylight, 255.0))
            fill_surface(
                ids,
                albedo,
                depth,
                trans,
                uv,
                ustart[k],
                ustart[k + 1],
                lid,
                rgb,
                plane[lid],
                True,
                xn,
                yn,
                ray,
                t_lut,
                lut_per_m,
                xs,
                spans,
            )
    shade(albedo, trans, grain, np.float32(airlight), ids, img)
    # 5. pedestrians: whole-figure pixel count (union of parts) and visible pixels
    h, w = ids.shape
    for i in range(n_live):
        o = live[i]
        if obj_ped[o] < 0:
            continue
        ped_total[o] = 0
        ped_seen[o] = 0
        ox = int(math.floor(obj_bbox[o, 0])) - 1
        oy = int(math.floor(obj_bbox[o, 1])) - 1
        bw = int(math.ceil(obj_bbox[o, 2])) - ox + 2
        bh = int(math.ceil(obj_bbox[o, 3])) - oy + 2
        if bw <= 0 or bh <= 0 or bw * bh > 4_000_000:
            continue
        mask = np.zeros((bh, bw), np.uint8)
        pxs, pspans = xs, spans
        if bh > xs.shape[0]:  # a figure taller than the image: scratch of its own size
            pxs = np.empty((bh, MAX_SPANS_PER_ROW))
            pspans = np.empty((bh * MAX_SPANS_PER_ROW, 3), np.int64)
        for k in range(obj_start[o], obj_start[o + 1]):
            if enabled[k]:
                fill_poly(mask, uv, ustart[k], ustart[k + 1], 1, ox, oy, pxs, pspans)
        total = 0
        seen = 0
        for yy in range(bh):
            gy = yy + oy
            for xx in range(bw):
                if mask[yy, xx]:
                    total += 1
                    gx = xx + ox
                    if 0 <= gy < h and 0 <= gx < w:
                        v = ids[gy, gx]
                        if v >= first_object_id and owner[v] == o:
                            seen += 1
        ped_total[o] = total
        ped_seen[o] = seen
    return first_object_id + surf_color.shape[0]


@njit(cache=True, nogil=True)
def ground_vertices(
    rel_s, is_dash, lat, order, s_cam, first_dash, step_m, x_tab, y_tab, h_tab, rot, origin, out
):
    """Camera coordinates of the road's ground polygons from their road-relative samples.

    Sample k sits at arc length ``s_cam + rel_s[k]`` (``first_dash + rel_s[k]`` for dashes) and
    lateral offset ``lat[k]``; the centreline comes from the road tables (step ``step_m``), and
    the road continues straight beyond either end. ``out[i]`` receives sample ``order[i]``.
    """
    n_tab = x_tab.shape[0]
    s_end = step_m * (n_tab - 1)
    for i in range(order.shape[0]):
        k = order[i]
        s = (first_dash if is_dash[k] else s_cam) + rel_s[k]
        if s <= 0.0:
            h = h_tab[0]
            cx = x_tab[0] + s * math.cos(h)
            cy = y_tab[0] + s * math.sin(h)
        elif s >= s_end:
            h = h_tab[n_tab - 1]
            cx = x_tab[n_tab - 1] + (s - s_end) * math.cos(h)
            cy = y_tab[n_tab - 1] + (s - s_end) * math.sin(h)
        else:
            q = s / step_m
            j = min(int(q), n_tab - 2)
            w = q - j
            cx = x_tab[j] + (x_tab[j + 1] - x_tab[j]) * w
            cy = y_tab[j] + (y_tab[j + 1] - y_tab[j]) * w
            h = h_tab[j] + (h_tab[j + 1] - h_tab[j]) * w
        dx = cx - lat[k] * math.sin(h) - origin[0]
        dy = cy + lat[k] * math.cos(h) - origin[1]
        dz = -origin[2]
        out[i, 0] = rot[0, 0] * dx + rot[0, 1] * dy + rot[0, 2] * dz
        out[i, 1] = rot[1, 0] * dx + rot[1, 1] * dy + rot[1, 2] * dz
        out[i, 2] = rot[2, 0] * dx + rot[2, 1] * dy + rot[2, 2] * dz


@njit(cache=True, nogil=True)
def pedestrian_truth(total, seen, bbox, feet, height, origin, beta, width, height_px):
    """Ground truth of the pedestrians whose figure reaches the image, nearest first.

    Returns object indices, boxes clipped to the image, distance to the body centre (m),
    visible fraction, fog transmission and the unclipped figure height (px).
    """
    objs = np.flatnonzero(total >= 0)
    n = objs.shape[0]
    dist = np.empty(n)
    for i in range(n):
        o = objs[i]
        dx = feet[o, 0] - origin[0]
        dy = feet[o, 1] - origin[1]
        dz = feet[o, 2] + 0.5 * height[o] - origin[2]
        dist[i] = math.sqrt(dx * dx + dy * dy + dz * dz)
    order = np.argsort(dist, kind="mergesort")
    out_obj = np.empty(n, np.int64)
    boxes = np.empty((n, 4), np.float32)
    d_out = np.empty(n)
    vis = np.empty(n)
    trans = np.empty(n)
    hpx = np.empty(n)
    lim = (width - 1.0, height_px - 1.0, width - 1.0, height_px - 1.0)
    for i in range(n):
        o = objs[order[i]]
        out_obj[i] = o
        for c in range(4):
            boxes[i, c] = min(max(bbox[o, c], 0.0), lim[c])
        d_out[i] = dist[order[i]]
        vis[i] = min(seen[o] / max(total[o], 1), 1.0)
        trans[i] = math.exp(-beta * d_out[i])
        hpx[i] = bbox[o, 3] - bbox[o, 1]
    return out_obj, boxes, d_out, vis, trans, hpx
