/* weights kernels of fertility_usd.core.native (see module.c for the rules every kernel keeps).
 *
 * The closest point on a style prim (TrianglePrims.closest) and the per-hair blend of
 * fertility_usd.core.weights (_weights_chunk's common path, _top_three, _merge_repeated), one
 * row at a time. numpy's operation order is kept term for term; np.maximum / np.minimum /
 * np.clip are mirrored with their exact rules (NaN propagates; on equal values the second
 * operand wins, so max(-0.0, 0.0) is +0.0), which decides the sign of zero weights. */
#include <math.h>
#include <stdint.h>

#if defined(__GNUC__)
#define FU_ALWAYS_INLINE static inline __attribute__((always_inline))
#else
#define FU_ALWAYS_INLINE static inline
#endif
#include <string.h>

/* The helpers below are written to compile without branches (maxsd / minsd and mask selects):
 * the region tests of a closest point go either way at random, and mispredicted branches
 * cost more than the arithmetic. */

/* c ? a : b by bit masks (m: all ones or zero) */
static inline double pick(uint64_t m, double a, double b)
{
    uint64_t ua, ub;
    memcpy(&ua, &a, 8);
    memcpy(&ub, &b, 8);
    ua = (ua & m) | (ub & ~m);
    memcpy(&a, &ua, 8);
    return a;
}
static inline uint64_t mask(int c) { return (uint64_t)0 - (uint64_t)(c != 0); }

/* np.maximum(a, b) and np.minimum(a, b) for float64 (the general rule, off the hot path) */
static inline double np_max(double a, double b) { return isnan(a) ? a : (isnan(b) ? b : (a > b ? a : b)); }
/* np.maximum(x, 0.0) where x is never -0.0 (a NaN stays, a negative becomes +0.0) */
static inline double np_max0(double x) { return pick(mask(0.0 > x), 0.0, x); }
/* np.clip(x, 0.0, 1.0) (numpy's _NPY_CLIP: a NaN stays; max then min, so -0.0 becomes +0.0) */
static inline double np_clip01(double x)
{
    double y = pick(mask(x > 0.0), x, 0.0);
    y = pick(mask(y < 1.0), y, 1.0);
    return pick(mask(x == x), y, x);
}
/* closest._unit_clip: np.maximum(x, 0), np.minimum(x, 1), NaN -> 0; the first step already
 * turns a NaN into 0 here, which the last one would do anyway */
static inline double unit_clip(double x)
{
    const double y = pick(mask(x > 0.0), x, 0.0);
    return pick(mask(y < 1.0), y, 1.0);
}

/* TrianglePrims.closest for one pair: `rows` (P, 17) is the prims' table row by row
 * (TrianglePrims.rows: one prim's constants side by side, a cache line or three) */
FU_ALWAYS_INLINE void prim_closest(const double *rows, int64_t prim, const double *p, double *bary, double *d2out)
{
    const double *t = rows + 17 * prim;
    const double ax = t[0], ay = t[1], az = t[2], e1x = t[3], e1y = t[4], e1z = t[5];
    const double e2x = t[6], e2y = t[7], e2z = t[8], e11 = t[9], e12 = t[10], e22 = t[11];
    const double e33 = t[12], i11 = t[13], i12 = t[14], i22 = t[15], flat = t[16];
    const double rx = p[0] - ax, ry = p[1] - ay, rz = p[2] - az;
    const double d1 = rx * e1x + ry * e1y + rz * e1z;
    const double d2 = rx * e2x + ry * e2y + rz * e2z;
    const double rr = rx * rx + ry * ry + rz * rz;
    double v = i11 * d1 + i12 * d2;
    double w = i12 * d1 + i22 * d2;
    const int inside = (flat > 0) & (v >= 0) & (w >= 0) & (v + w <= 1);
    double best = pick(mask(inside), rr - v * d1 - w * d2, INFINITY);
    uint64_t m;
    /* edge a->b, then a->c, then b->c (from b = a + e1 along e3 = e2 - e1); a strict < keeps
     * the earlier case on ties, as numpy's masks do */
    double s = unit_clip(d1 / e11);
    double dist = rr - 2.0 * s * d1 + s * s * e11;
    m = mask(dist < best);
    best = pick(m, dist, best); v = pick(m, s, v); w = pick(m, 0.0, w);
    s = unit_clip(d2 / e22);
    dist = rr - 2.0 * s * d2 + s * s * e22;
    m = mask(dist < best);
    best = pick(m, dist, best); v = pick(m, 0.0, v); w = pick(m, s, w);
    const double d3 = (d2 - d1) - (e12 - e11);
    s = unit_clip(d3 / e33);
    dist = (rr - 2.0 * d1 + e11) - 2.0 * s * d3 + s * s * e33;
    m = mask(dist < best);
    best = pick(m, dist, best); v = pick(m, 1.0 - s, v); w = pick(m, s, w);
    if (bary) {
        bary[0] = np_clip01(1.0 - v - w);
        bary[1] = np_clip01(v);
        bary[2] = np_clip01(w);
    }
    /* best is never -0.0 (rr >= +0 and every distance is rr plus or minus terms) */
    if (d2out) *d2out = np_max0(best);
}

/* prim_closest's squared distance alone: inlined with no barycentrics to write, the compiler
 * drops the steps that only they need (the same speed as a copy without them) */
static double prim_d2(const double *rows, int64_t prim, const double *p)
{
    double d2;
    prim_closest(rows, prim, p, 0, &d2);
    return d2;
}

/* TrianglePrims.closest over pairs (p[i], prim[i, j]): table (P, 17), points (n, 3), prim (n, k) (negative
 * indices count from the end, as np.take), bary (n, k, 3) and d2 (n, k), either may be NULL */
void fu_prims_closest(const double *table, int64_t P, const double *points, const int64_t *prim, int64_t n,
                      int64_t k, double *bary, double *d2)
{
    for (int64_t i = 0; i < n; i++)
        for (int64_t j = 0; j < k; j++) {
            const int64_t at = i * k + j;
            int64_t q = prim[at];
            if (q < 0) q += P;
            if (bary)
                prim_closest(table, q, points + 3 * i, bary + 3 * at, d2 ? d2 + at : 0);
            else if (d2)
                d2[at] = prim_d2(table, q, points + 3 * i);
        }
}

/* prim_d2 for four prims at once (the rings' lanes, below): the same operations lane by lane,
 * so the same bits; ~2.4x the scalar speed on AVX2, where a ring's three divisions a prim were
 * most of its time (GCC's vector types: two SSE2 halves elsewhere, still ahead of scalar) */
#if defined(__GNUC__) && !defined(__clang__)
/* the four-lane helpers are always inlined: no call passes a vector, whatever the target */
#pragma GCC diagnostic ignored "-Wpsabi"
#endif
typedef double v4d __attribute__((vector_size(32)));
typedef int64_t v4i __attribute__((vector_size(32)));
typedef double v4d_u __attribute__((vector_size(32), aligned(8), may_alias));
#define LANE_FIELDS 17
#define LANE_GROUP (LANE_FIELDS * 4)

FU_ALWAYS_INLINE v4d vsel(v4i m, v4d a, v4d b) { return (v4d)(((v4i)a & m) | ((v4i)b & ~m)); }
FU_ALWAYS_INLINE v4d vunit_clip(v4d x, v4d zero, v4d one)
{
    const v4d y = vsel(x > zero, x, zero);
    return vsel(y < one, y, one);
}

/* group: one ring's four prims, field by field (fu_ring_lanes) */
FU_ALWAYS_INLINE v4d lanes_d2(const double *group, double px, double py, double pz)
{
    const v4d_u *f = (const v4d_u *)group;
    const v4d zero = {0.0, 0.0, 0.0, 0.0}, one = {1.0, 1.0, 1.0, 1.0};
    const v4d inf = {INFINITY, INFINITY, INFINITY, INFINITY};
    const v4d rx = px - f[0], ry = py - f[1], rz = pz - f[2];
    const v4d d1 = rx * f[3] + ry * f[4] + rz * f[5];
    const v4d d2 = rx * f[6] + ry * f[7] + rz * f[8];
    const v4d rr = rx * rx + ry * ry + rz * rz;
    const v4d e11 = f[9], e12 = f[10], e22 = f[11], e33 = f[12];
    const v4d v = f[13] * d1 + f[14] * d2;
    const v4d w = f[14] * d1 + f[15] * d2;
    const v4i inside = (f[16] > zero) & (v >= zero) & (w >= zero) & (v + w <= one);
    v4d best = vsel(inside, rr - v * d1 - w * d2, inf);
    v4d s = vunit_clip(d1 / e11, zero, one);
    v4d dist = rr - 2.0 * s * d1 + s * s * e11;
    best = vsel(dist < best, dist, best);
    s = vunit_clip(d2 / e22, zero, one);
    dist = rr - 2.0 * s * d2 + s * s * e22;
    best = vsel(dist < best, dist, best);
    const v4d d3 = (d2 - d1) - (e12 - e11);
    s = vunit_clip(d3 / e33, zero, one);
    dist = (rr - 2.0 * d1 + e11) - 2.0 * s * d3 + s * s * e33;
    best = vsel(dist < best, dist, best);
    return vsel(zero > best, zero, best);
}

/* Every ring's prims as lanes: ring c's prims j = 0, 1, ... in group group_ptr[c] + j / 4, lane
 * j % 4, field k at lanes[group * 68 + 4 k + lane] (a ring's last group padded with its first
 * prim; those lanes are never read back). table (P, 17), ring_ptr (G + 1), group_ptr (G + 1). */
void fu_ring_lanes(const double *table, const int64_t *ring_ptr, const int64_t *ring_prims, int64_t G,
                   const int64_t *group_ptr, double *lanes)
{
    for (int64_t c = 0; c < G; c++) {
        const int64_t lo = ring_ptr[c], size = ring_ptr[c + 1] - lo;
        for (int64_t j = 0; j < (size + 3) / 4 * 4; j++) {
            const int64_t q = ring_prims[lo + (j < size ? j : 0)];
            double *at = lanes + (group_ptr[c] + j / 4) * LANE_GROUP + j % 4;
            for (int k = 0; k < LANE_FIELDS; k++) at[4 * k] = table[LANE_FIELDS * q + k];
        }
    }
}

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && defined(__linux__)
#define FU_AVX2_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define FU_AVX2_CLONES
#endif

/* a ring this long or longer is measured prim by prim (its distances do not fit the stack row) */
#define RING_LANES_CAP 64

/* weights._vertex_prims_into for the points vertices[0:n] (NULL: start .. start + n): each
 * point's closest prim among its cell's ring, first on ties. A ring of at most `width` prims
 * takes np.argmin's rule (a NaN distance wins, the first one); a longer ring takes
 * _best_prims's (first within the minimum; a NaN minimum finds none: -1). The distances come
 * four prims at a time from `lanes`, `group_ptr` (fu_ring_lanes). */
FU_AVX2_CLONES
void fu_vertex_prims(const double *table, const double *lanes, const int64_t *group_ptr, const double *points,
                     const int64_t *vertex_cell, const int64_t *ring_ptr, const int64_t *ring_prims, int64_t width,
                     const int64_t *vertices, int64_t start, int64_t n, int64_t *out)
{
    double d2s[RING_LANES_CAP];
    for (int64_t i = 0; i < n; i++) {
        const int64_t v = vertices ? vertices[i] : start + i;
        const int64_t cell = vertex_cell[v];
        int64_t found = -1;
        if (cell >= 0) {
            const int64_t lo = ring_ptr[cell], hi = ring_ptr[cell + 1];
            const int64_t size = hi - lo;
            const double *p = points + 3 * v;
            const int by_lanes = size < RING_LANES_CAP;
            if (by_lanes) {
                const double *group = lanes + group_ptr[cell] * LANE_GROUP;
                for (int64_t j = 0; j < size; j += 4)
                    *(v4d_u *)(d2s + j) = lanes_d2(group + (j / 4) * LANE_GROUP, p[0], p[1], p[2]);
            }
            if (size > 0 && size <= width) {
                double best = 0.0;
                for (int64_t r = 0; r < size; r++) {
                    const double d2 = by_lanes ? d2s[r] : prim_d2(table, ring_prims[lo + r], p);
                    if (r == 0 || (!isnan(best) && (d2 < best || isnan(d2)))) { best = d2; found = ring_prims[lo + r]; }
                }
            } else if (size > 0) {
                double best = INFINITY;
                int nan_seen = 0;
                for (int64_t r = 0; r < size; r++) {
                    const double d2 = by_lanes ? d2s[r] : prim_d2(table, ring_prims[lo + r], p);
                    if (isnan(d2)) nan_seen = 1;
                    else if (found < 0 || d2 < best) { best = d2; found = ring_prims[lo + r]; }
                }
                if (nan_seen) found = -1;
            }
        }
        out[v] = found;
    }
}

/* weights._top_three for one row of k <= 9 slots */
static void top_three(const int64_t *ids, const double *w, int k, int64_t *out_i, double *out_w)
{
    double tot[9];
    int first[9];
    for (int j = 0; j < k; j++) { tot[j] = w[j]; first[j] = 1; }
    for (int j = 1; j < k; j++)
        for (int i = 0; i < j; i++)
            if (ids[i] == ids[j]) {
                tot[i] = tot[i] + w[j];
                tot[j] = tot[j] + w[i];
                first[j] = 0;
            }
    for (int j = 0; j < k; j++)
        if (!first[j]) tot[j] = -1.0;
    for (int r = 0; r < 3; r++) {
        double best_v = tot[0];
        int64_t best_i = ids[0];
        int best_j = 0;
        for (int j = 1; j < k; j++)
            if (tot[j] > best_v) { best_v = tot[j]; best_i = ids[j]; best_j = j; }
        out_i[r] = best_i;
        out_w[r] = np_max(best_v, 0.0);
        if (r < 2) tot[best_j] = -2.0;
    }
}

/* weights._merge_repeated for one row, in place */
static void merge_repeated(int64_t *i, double *w)
{
    for (int k = 1; k < 3; k++)
        for (int j = 0; j < k; j++)
            if (i[k] == i[j]) { w[j] = w[j] + w[k]; w[k] = 0.0; }
    static const int net[3][2] = {{0, 1}, {1, 2}, {0, 1}};
    for (int s = 0; s < 3; s++) {
        const int a = net[s][0], b = net[s][1];
        if (w[b] > w[a]) {
            const double tw = w[a]; w[a] = w[b]; w[b] = tw;
            const int64_t ti = i[a]; i[a] = i[b]; i[b] = ti;
        }
    }
    for (int k = 0; k < 3; k++) w[k] = np_max(w[k], 0.0);
    double total = w[0] + w[1];
    total += w[2];
    if (total > 0)
        for (int k = 0; k < 3; k++) w[k] = w[k] / total;
}

/* Skin.evaluate then weights._weights_chunk then _merge_repeated for the rows of one block
 * whose triangle's corners all have a prim (or none has: bald, -1) and hold no split: points
 * (n, 3) written for every row, gi, gw (n, 3) there; rest[r] = 1 marks the other rows (an
 * island's edge, a split triangle), which the caller computes (their gi, gw rows untouched). */
void fu_weights_rows(const double *table, const int64_t *prims, const int64_t *triangles, const double *skin_points,
                     const int64_t *vertex_prim, const uint8_t *has_extra, const int64_t *tri,
                     const double *tri_bary, int64_t n, double *points, int64_t *gi, double *gw, uint8_t *rest)
{
    for (int64_t r = 0; r < n; r++) {
        const int64_t t = tri[r];
        const int64_t *corner = triangles + 3 * t;
        const double *tb = tri_bary + 3 * r;
        double *p = points + 3 * r;
        /* Skin._interpolate_block: o = b0 v0; o += b1 v1; o += b2 v2 */
        for (int m = 0; m < 3; m++) {
            double o = tb[0] * skin_points[3 * corner[0] + m];
            o += tb[1] * skin_points[3 * corner[1] + m];
            o += tb[2] * skin_points[3 * corner[2] + m];
            p[m] = o;
        }
        const int64_t a = vertex_prim[corner[0]], b = vertex_prim[corner[1]], c = vertex_prim[corner[2]];
        int64_t *oi = gi + 3 * r;
        double *ow = gw + 3 * r;
        const int some_none = (a < 0) | (b < 0) | (c < 0), all_none = (a < 0) & (b < 0) & (c < 0);
        rest[r] = 0;
        if (all_none) {
            for (int m = 0; m < 3; m++) { oi[m] = -1; ow[m] = 0.0; }
        } else if (some_none || has_extra[t]) {
            rest[r] = 1;
            continue;
        } else if (a == b && b == c) {
            prim_closest(table, a, p, ow, 0);
            for (int m = 0; m < 3; m++) oi[m] = prims[3 * a + m];
        } else if (a == b || b == c || a == c) {
            /* two corners share a prim: one corner with both weights */
            const int odd_first = b == c;
            const int64_t pp = odd_first ? b : a;
            const int64_t qq = odd_first ? a : (a == b ? c : b);
            const double wq = odd_first ? tb[0] : (a == b ? tb[2] : tb[1]);
            const int64_t cp[2] = {pp, qq};
            int64_t ids[6];
            double bw[6];
            const double f[2] = {1.0 - wq, wq};
            for (int j = 0; j < 2; j++) {
                prim_closest(table, cp[j], p, bw + 3 * j, 0);
                for (int m = 0; m < 3; m++) { bw[3 * j + m] *= f[j]; ids[3 * j + m] = prims[3 * cp[j] + m]; }
            }
            top_three(ids, bw, 6, oi, ow);
        } else {
            const int64_t c3[3] = {a, b, c};
            int64_t ids[9];
            double bw[9];
            for (int j = 0; j < 3; j++) {
                prim_closest(table, c3[j], p, bw + 3 * j, 0);
                for (int m = 0; m < 3; m++) { bw[3 * j + m] *= tb[j]; ids[3 * j + m] = prims[3 * c3[j] + m]; }
            }
            top_three(ids, bw, 9, oi, ow);
        }
        merge_repeated(oi, ow);
    }
}
