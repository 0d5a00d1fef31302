/* rest kernels of fertility_usd.core.native (see module.c for the rules every kernel keeps):
 * the style mesh's border straightening, its cell tables and the refined graph's insertions,
 * each the same integers (and the same float operations, in numpy's order) as its numpy twin. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* an index array of 4- or 8-byte integers */
static inline int64_t fu_ix(const void *a, int64_t isz, int64_t i)
{
    return isz == 4 ? (int64_t)((const int32_t *)a)[i] : ((const int64_t *)a)[i];
}

static inline void fu_setix(void *a, int64_t isz, int64_t i, int64_t v)
{
    if (isz == 4) ((int32_t *)a)[i] = (int32_t)v;
    else ((int64_t *)a)[i] = v;
}

/* core.geodesic.crossing_edges, gathered: the rows (lo, hi) of the (m, 2) edges whose ends have
 * different labels, in list order, into out (same integer size as the edges). Returns the count. */
int64_t fu_crossing_rows(const void *edges, int64_t isz, int64_t m, const int64_t *label, void *out)
{
    int64_t k = 0;
    for (int64_t e = 0; e < m; e++) {
        int64_t a = fu_ix(edges, isz, 2 * e), b = fu_ix(edges, isz, 2 * e + 1);
        if (label[a] != label[b]) {
            fu_setix(out, isz, 2 * k, a);
            fu_setix(out, isz, 2 * k + 1, b);
            k++;
        }
    }
    return k;
}

/* geodesic.straighten_borders' estimate_at: the straight line to the cell's seed,
 * ((dx*dx + dy*dy) + dz*dz) as numpy adds the columns, unless the path is more than
 * max_stretch times longer */
static inline double fu_estimate(const double *p, const double *s, double path, double max_stretch)
{
    double dx = p[0] - s[0], dy = p[1] - s[1], dz = p[2] - s[2];
    dx *= dx;
    dy *= dy;
    dz *= dz;
    dx += dy;
    dx += dz;
    double straight = sqrt(dx);
    return path <= max_stretch * straight ? straight : path;
}

typedef struct {
    int64_t *v, *cand;
    double *path, *est;
    int64_t size, cap;
} fu_offers;

static int fu_offer(fu_offers *o, int64_t v, int64_t cand, double path, double est)
{
    if (o->size == o->cap) {
        int64_t cap = o->cap ? 2 * o->cap : 1024;
        int64_t *nv = (int64_t *)realloc(o->v, (size_t)cap * sizeof(int64_t));
        if (!nv) return -1;
        o->v = nv;
        int64_t *nc = (int64_t *)realloc(o->cand, (size_t)cap * sizeof(int64_t));
        if (!nc) return -1;
        o->cand = nc;
        double *np_ = (double *)realloc(o->path, (size_t)cap * sizeof(double));
        if (!np_) return -1;
        o->path = np_;
        double *ne = (double *)realloc(o->est, (size_t)cap * sizeof(double));
        if (!ne) return -1;
        o->est = ne;
        o->cap = cap;
    }
    o->v[o->size] = v;
    o->cand[o->size] = cand;
    o->path[o->size] = path;
    o->est[o->size] = est;
    o->size++;
    return 0;
}

static int fu_cmp_i64(const void *a, const void *b)
{
    int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
    return (x > y) - (x < y);
}

/* lexsort((est, v)) then the first of each v: the least estimate, the first offer in list order
 * among equal ones; NaN sorts last */
static inline int fu_better_offer(double est, double best)
{
    return est < best || (isnan(best) && !isnan(est));
}

/* round 1's offers of border edges [e0, e1): the b-side ones (edge order) at ov[e0..], the
 * a-side ones at ov[k + e0..] (k: the border's length), with their cells oc, paths op and
 * estimates oe; counts[0], counts[1] get how many of each. The ends' own estimates are made
 * per edge, not kept: they are numpy's round-1 values (the state does not change in round 1),
 * and a block writes nothing shared (blocks run side by side). */
void fu_straighten_offers(const double *points, const double *seeds, const int64_t *label, const double *dist,
                          const int64_t *border, int64_t k, int64_t e0, int64_t e1, double max_stretch,
                          double keep_margin, int64_t *ov, int64_t *oc, double *op, double *oe, int64_t *counts)
{
    int64_t nb = e0, na = k + e0;
    for (int64_t e = e0; e < e1; e++) {
        int64_t a = border[2 * e], b = border[2 * e + 1];
        int64_t la = label[a], lb = label[b];
        if (la == lb || (la < lb ? la : lb) < 0) continue;
        const double *pa = points + 3 * a, *pb = points + 3 * b;
        double own_a = fu_estimate(pa, seeds + 3 * la, dist[a], max_stretch);
        double own_b = fu_estimate(pb, seeds + 3 * lb, dist[b], max_stretch);
        double d0 = pa[0] - pb[0], d1 = pa[1] - pb[1], d2 = pa[2] - pb[2];
        d0 = d0 * d0;
        d1 = d1 * d1;
        d2 = d2 * d2;
        double w = sqrt((d0 + d1) + d2);
        double path_b = dist[a] + w, est_b = fu_estimate(pb, seeds + 3 * la, path_b, max_stretch);
        if (est_b < own_b * keep_margin) { ov[nb] = b; oc[nb] = la; op[nb] = path_b; oe[nb] = est_b; nb++; }
        double path_a = dist[b] + w, est_a = fu_estimate(pa, seeds + 3 * lb, path_a, max_stretch);
        if (est_a < own_a * keep_margin) { ov[na] = a; oc[na] = lb; op[na] = path_a; oe[na] = est_a; na++; }
    }
    counts[0] = nb - e0;
    counts[1] = na - k - e0;
}

/* core.geodesic.straighten_borders from round 1's offers (m of them, in numpy's order:
 * fu_straighten_offers'): label (n,) int64 and dist (n,) float64 are updated in place (the
 * caller's copies), moved (n,) uint8 marks every vertex that changed cell. Rows of the CSR
 * (indptr/indices of isz bytes, data float64) are read as stored. Returns 0, or -1 (out of
 * memory: the caller runs numpy). */
int64_t fu_straighten_rounds(int64_t n, const void *indptr, const void *indices, int64_t isz, const double *data,
                             const double *points, const double *seeds, int64_t *label, double *dist,
                             const int64_t *ov, const int64_t *oc, const double *op, const double *oe, int64_t m,
                             double max_stretch, int64_t max_rounds, double keep_margin, uint8_t *moved)
{
    int64_t rc = -1;
    /* numpy's own estimates start as NaN, filled when first needed (and again while NaN):
     * here "known" says which are filled, so nothing is written at the vertices never looked
     * at; slot holds 1 + the best offer's index this round (0: none); both calloc'd (lazy).
     * Round 1's own estimates need no keeping: a vertex's stands until it moves, and a move
     * sets it, so made again at first need it is the same value */
    double *own = (double *)malloc((size_t)(n > 0 ? n : 1) * sizeof(double));
    uint8_t *known = (uint8_t *)calloc((size_t)(n > 0 ? n : 1), 1);
    int64_t *slot = (int64_t *)calloc((size_t)(n > 0 ? n : 1), sizeof(int64_t));
    int64_t *vnew = NULL;
    fu_offers o = {0};
    if (!own || !slot || !known) goto done;
    for (int64_t i = 0; i < m; i++)
        if (fu_offer(&o, ov[i], oc[i], op[i], oe[i])) goto done;
    int64_t vcap = 0;
    for (int64_t round = 0; round < max_rounds; round++) {
        if (o.size == 0) break;
        /* the best offer per vertex, then the vertices ascending */
        int64_t nv = 0;
        if (vcap < o.size) {
            free(vnew);
            vcap = o.size;
            vnew = (int64_t *)malloc((size_t)vcap * sizeof(int64_t));
            if (!vnew) goto done;
        }
        for (int64_t i = 0; i < o.size; i++) {
            int64_t v = o.v[i], s = slot[v] - 1;
            if (s < 0) { slot[v] = i + 1; vnew[nv++] = v; }
            else if (fu_better_offer(o.est[i], o.est[s])) slot[v] = i + 1;
        }
        qsort(vnew, (size_t)nv, sizeof(int64_t), fu_cmp_i64);
        for (int64_t j = 0; j < nv; j++) {
            int64_t v = vnew[j], s = slot[v] - 1;
            label[v] = o.cand[s];
            own[v] = o.est[s];
            known[v] = 1;
            dist[v] = o.path[s];
            moved[v] = 1;
            slot[v] = 0;
        }
        /* the next offers: the edges leaving the changed vertices, ascending, in CSR row order */
        o.size = 0;
        for (int64_t j = 0; j < nv; j++) {
            int64_t u = vnew[j], cu = label[u];
            int64_t e1 = fu_ix(indptr, isz, u + 1);
            for (int64_t e = fu_ix(indptr, isz, u); e < e1; e++) {
                int64_t v = fu_ix(indices, isz, e), lv = label[v];
                if (cu == lv || cu < 0 || lv < 0) continue;
                double path = dist[u] + data[e];
                double est = fu_estimate(points + 3 * v, seeds + 3 * cu, path, max_stretch);
                if (!known[v] || isnan(own[v])) {
                    own[v] = fu_estimate(points + 3 * v, seeds + 3 * lv, dist[v], max_stretch);
                    known[v] = 1;
                }
                if (est < own[v] * keep_margin && fu_offer(&o, v, cu, path, est)) goto done;
            }
        }
    }
    rc = 0;
done:
    free(own);
    free(known);
    free(slot);
    free(vnew);
    free(o.v);
    free(o.cand);
    free(o.path);
    free(o.est);
    return rc;
}

/* The style mesh's "cells" pass over the refined triangles (T', 3) int64: tri_cells (t0, 3) the
 * cells of the first t0 triangles' corners, and three (T',) the triangles, ascending, whose
 * three corners lie in three different cells (none -1). Rows [r0, r1) only (tri_cells for
 * those below t0); three's entries of the block start at three + r0. Returns their count. */
int64_t fu_three_cells(const int64_t *cell, const int64_t *tris, int64_t r0, int64_t r1, int64_t t0,
                       int64_t *tri_cells, int64_t *three)
{
    int64_t k = 0;
    int64_t *out = three + r0;
    for (int64_t t = r0; t < r1; t++) {
        int64_t c0 = cell[tris[3 * t]], c1 = cell[tris[3 * t + 1]], c2 = cell[tris[3 * t + 2]];
        if (t < t0) { tri_cells[3 * t] = c0; tri_cells[3 * t + 1] = c1; tri_cells[3 * t + 2] = c2; }
        if (c0 != c1 && c1 != c2 && c0 != c2 && c0 >= 0 && c1 >= 0 && c2 >= 0) out[k++] = t;
    }
    return k;
}

/* The style edges: the cell pairs (min, max) of the (K, 2) int64 vertex pairs whose cells differ
 * (both >= 0), sorted by (lo, hi), no repeats (style_mesh._unique_pairs of them): a counting sort
 * on lo over the m cells; within a lo, repeats are dropped by marking (a style edge is crossed by
 * many skin edges) and the few distinct his sorted. out (K, 2) int64.
 * Returns the count, or -1 (out of memory). */
int64_t fu_cell_pairs(const int64_t *pairs, int64_t k, const int64_t *cell, int64_t m, int64_t *out)
{
    int64_t *start = (int64_t *)calloc((size_t)(m + 1), sizeof(int64_t));
    int64_t *seen = (int64_t *)malloc((size_t)(m > 0 ? m : 1) * sizeof(int64_t));
    int64_t *his = (int64_t *)malloc((size_t)(k > 0 ? k : 1) * sizeof(int64_t));
    if (!start || !his || !seen) { free(start); free(his); free(seen); return -1; }
    for (int64_t c = 0; c < m; c++) seen[c] = -1;
    /* pass 1: the pairs kept, (lo, hi) packed in out (read back in pass 2: no second gather) */
    int64_t kept = 0;
    for (int64_t i = 0; i < k; i++) {
        int64_t a = cell[pairs[2 * i]], b = cell[pairs[2 * i + 1]];
        if (a == b || (a < b ? a : b) < 0) continue;
        int64_t lo = a < b ? a : b;
        start[lo + 1]++;
        out[2 * kept] = lo;
        out[2 * kept + 1] = a < b ? b : a;
        kept++;
    }
    for (int64_t c = 0; c < m; c++) start[c + 1] += start[c];
    for (int64_t i = 0; i < kept; i++) his[start[out[2 * i]]++] = out[2 * i + 1];
    /* start[c] is now the end of c's run (the start of c + 1's) */
    int64_t u = 0, s = 0;
    for (int64_t c = 0; c < m; c++) {
        int64_t e = start[c], len = 0;
        int64_t *h = his + s;
        for (int64_t i = 0; i < e - s; i++)
            if (seen[h[i]] != c) { seen[h[i]] = c; h[len++] = h[i]; }
        if (len > 32) qsort(h, (size_t)len, sizeof(int64_t), fu_cmp_i64);
        else
            for (int64_t i = 1; i < len; i++) {
                int64_t x = h[i], j = i - 1;
                while (j >= 0 && h[j] > x) { h[j + 1] = h[j]; j--; }
                h[j + 1] = x;
            }
        for (int64_t i = 0; i < len; i++) {
            out[2 * u] = c;
            out[2 * u + 1] = h[i];
            u++;
        }
        s = e;
    }
    free(start);
    free(seen);
    free(his);
    return u;
}

/* core.graph.add_vertex_edges' CSR: entries (rows[i], cols[i], w[i]) (sorted by row, then col)
 * inserted at the end of their rows of the old (n_old, n_old) matrix, which grows to n rows:
 * np.insert's merge at indptr_old[row + 1], the values in order at equal positions. Old arrays
 * of isz bytes, new ones of osz. fu_csr_insert_indptr writes the (n + 1) new row pointers;
 * fu_csr_insert_rows then the entries of rows [r0, r1) (blocks of rows run side by side). */
void fu_csr_insert_indptr(int64_t n_old, int64_t n, const void *indptr, int64_t isz, int64_t k, const int64_t *rows,
                          void *out_indptr, int64_t osz)
{
    int64_t i = 0, nnz = fu_ix(indptr, isz, n_old);
    fu_setix(out_indptr, osz, 0, 0);
    for (int64_t r = 0; r < n; r++) {
        while (i < k && rows[i] == r) i++;
        fu_setix(out_indptr, osz, r + 1, (r < n_old ? fu_ix(indptr, isz, r + 1) : nnz) + i);
    }
}

static void fu_copy_ix(const void *src, int64_t isz, int64_t s, void *dst, int64_t osz, int64_t d, int64_t len)
{
    if (len <= 0) return;
    if (isz == osz) memcpy((char *)dst + d * osz, (const char *)src + s * isz, (size_t)(len * isz));
    else
        for (int64_t j = 0; j < len; j++) fu_setix(dst, osz, d + j, fu_ix(src, isz, s + j));
}

static void fu_copy_data(const double *data, const int64_t *entry, int64_t s, double *dst, int64_t d, int64_t len)
{
    if (len <= 0) return;
    if (!entry) memcpy(dst + d, data + s, (size_t)len * sizeof(double));
    else
        for (int64_t j = 0; j < len; j++) dst[d + j] = data[entry[s + j]];
}

/* entry: NULL, or the old matrix is graph_from_layout's and its entry j is data[entry[j]] */
void fu_csr_insert_rows(int64_t n_old, const void *indptr, const void *indices, int64_t isz, const double *data,
                        const int64_t *entry, int64_t k, const int64_t *rows, const int64_t *cols, const double *w, const void *out_indptr,
                        void *out_indices, int64_t osz, double *out_data, int64_t r0, int64_t r1)
{
    int64_t nnz = fu_ix(indptr, isz, n_old);
#define FU_OLD_START(r) ((r) < n_old ? fu_ix(indptr, isz, (r)) : nnz)
    int64_t lo = 0, hi = k; /* the first insertion at a row >= r0 */
    while (lo < hi) {
        int64_t mid = lo + (hi - lo) / 2;
        if (rows[mid] < r0) lo = mid + 1;
        else hi = mid;
    }
    int64_t i = lo, src = FU_OLD_START(r0), dst = fu_ix(out_indptr, osz, r0);
    while (i < k && rows[i] < r1) {
        int64_t r = rows[i], end = FU_OLD_START(r + 1);
        fu_copy_ix(indices, isz, src, out_indices, osz, dst, end - src);
        fu_copy_data(data, entry, src, out_data, dst, end - src);
        dst += end - src;
        src = end;
        for (; i < k && rows[i] == r; i++, dst++) {
            fu_setix(out_indices, osz, dst, cols[i]);
            out_data[dst] = w[i];
        }
    }
    int64_t end = FU_OLD_START(r1);
    fu_copy_ix(indices, isz, src, out_indices, osz, dst, end - src);
    fu_copy_data(data, entry, src, out_data, dst, end - src);
#undef FU_OLD_START
}

/* out[i] = src[idx[i]] for i in [i0, i1) (numpy's take of a float64 array by int64 indices) */
void fu_take_f64(const double *src, const int64_t *idx, int64_t i0, int64_t i1, double *out)
{
    for (int64_t i = i0; i < i1; i++) out[i] = src[idx[i]];
}
