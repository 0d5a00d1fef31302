/* dijkstra kernels of fertility_usd.core.native (see module.c for the rules every kernel keeps).
 *
 * scipy.sparse.csgraph.dijkstra (scipy >= 1.16, min_only or one source) keeps a
 * std::priority_queue of pairs (-dist, vertex): the top is the least distance and, among equal
 * distances, the GREATEST vertex id (pairs compare lexicographically). A vertex is pushed again
 * on every strict improvement and stale entries are skipped when popped. That order is total on
 * the live entries (one per vertex: an entry is live while its distance is the vertex's
 * current one, and distances only fall), so the sequence of scanned vertices, and with it every
 * distance, predecessor and source, is fixed by the order alone, not by how the heap is built.
 * This file keeps the same lazy entries in a radix heap that pops in the same order.
 *
 * The scan is scipy's: next = dist(u) + w, kept only when next <= inf (a NaN weight is no edge)
 * and dist(v) > next (strictly: the first vertex to reach a distance keeps it). */
#if defined(__linux__)
#define _DEFAULT_SOURCE /* madvise */
#include <sys/mman.h>
#endif
#include <stdint.h>

#include "grid.h"
#include <stdlib.h>
#include <math.h>

/* The search reads the graph in scipy's visiting order, which jumps over the whole mesh: it
 * is bound by cache (and TLB) misses. It runs on a copy laid out for that: one 16-byte record
 * per vertex (distance, row start: half the lines of the CSR's and the outputs' arrays) and
 * each row's (column, weight) pairs side by side (one miss, not two), on huge pages. A heap
 * entry carries the predecessor and source of the improvement that pushed it, and they are
 * written to the outputs once, when the vertex is scanned (the live entry is the vertex's
 * last strict improvement): no read of the source array at every scan (its miss was a fifth
 * of the search's time), and one write of each output per vertex instead of one per
 * improvement. */
typedef struct {
    double dist;
    int64_t start;
} fu_vertex;

typedef struct {
    int64_t j;
    double w;
} fu_arc;

/* The copies are read at random: on 4 kB pages nearly every read would miss the TLB too, so
 * they ask for huge pages where the system gives them on request (Linux: madvise). */
static void *fu_alloc_big(size_t bytes, void **block)
{
    size_t huge = (size_t)1 << 21;
    char *p = (char *)malloc(bytes + huge);
    *block = p;
    if (!p)
        return NULL;
    char *at = (char *)(((uintptr_t)p + huge - 1) / huge * huge);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    if (bytes >= huge)
        madvise(at, bytes / huge * huge, MADV_HUGEPAGE);
#endif
    return at;
}

/* A radix heap (monotone queue: a Dijkstra never pushes below the distance last popped):
 * entries live in bucket b = the highest bit where their key differs from the last popped key
 * (0: equal to it), and a pop refills bucket 0 from the lowest non-empty bucket. Its moves are
 * sequential passes over short arrays, where a binary heap jumps through memory at every
 * level: the search's time is cache misses. Keys are the distances' bits (for doubles >= +0
 * the bits order as the values do; a distance here is never -0: sums start from +0).
 * Bucket 0, all of one distance, is a max-heap on the vertex: scipy's tie order. */
typedef struct {
    uint64_t k;
    int64_t start;       /* v's row: known with the entry, not only after v's record */
    int32_t v, degree;
    int32_t pred, source; /* of the improvement that pushed it: v's own once it is scanned */
} fu_entry;

typedef struct {
    fu_entry *a;
    int64_t size, cap;
} fu_bucket;

typedef struct {
    fu_bucket b[65];
    uint64_t last;
    int64_t size;
} fu_radix;

static uint64_t fu_bits(double d)
{
    union {
        double d;
        uint64_t u;
    } x;
    x.d = d;
    return x.u;
}

static double fu_value(uint64_t k)
{
    union {
        double d;
        uint64_t u;
    } x;
    x.u = k;
    return x.d;
}

static int fu_bucket_of(uint64_t k, uint64_t last)
{
    return k == last ? 0 : 64 - __builtin_clzll(k ^ last);
}

static inline int fu_append(fu_bucket *b, fu_entry e)
{
    if (b->size == b->cap) {
        int64_t cap = b->cap ? 2 * b->cap : 256;
        fu_entry *a = (fu_entry *)realloc(b->a, (size_t)cap * sizeof(fu_entry));
        if (!a)
            return -1;
        b->a = a;
        b->cap = cap;
    }
    b->a[b->size++] = e;
    return 0;
}

/* bucket 0 as a binary max-heap on v */
static int fu_zero_push(fu_bucket *b, fu_entry e)
{
    if (fu_append(b, e))
        return -1;
    fu_entry *a = b->a;
    int64_t i = b->size - 1;
    while (i > 0) {
        int64_t parent = (i - 1) >> 1;
        if (a[parent].v >= e.v)
            break;
        a[i] = a[parent];
        i = parent;
    }
    a[i] = e;
    return 0;
}

static fu_entry fu_zero_pop(fu_bucket *b)
{
    fu_entry *a = b->a;
    fu_entry top = a[0];
    int64_t size = --b->size;
    if (size == 0)
        return top;
    fu_entry e = a[size];
    int64_t i = 0;
    for (;;) {
        int64_t c = 2 * i + 1;
        if (c >= size)
            break;
        if (c + 1 < size && a[c + 1].v > a[c].v)
            c++;
        if (a[c].v <= e.v)
            break;
        a[i] = a[c];
        i = c;
    }
    a[i] = e;
    return top;
}

static inline int fu_radix_push(fu_radix *h, uint64_t k, int64_t v, int64_t start, int64_t end, int64_t pred,
                                int64_t source)
{
    fu_entry e;
    e.k = k;
    e.v = (int32_t)v;
    e.start = start;
    e.degree = (int32_t)(end - start);
    e.pred = (int32_t)pred;
    e.source = (int32_t)source;
    int b = fu_bucket_of(k, h->last);
    h->size++;
    return b == 0 ? fu_zero_push(&h->b[0], e) : fu_append(&h->b[b], e);
}

/* the next entry in scipy's order (h->last: its key); the heap must not be empty. Stale
 * entries come out too, and the caller skips them by their vertex's scanned bit (dropping them
 * here instead, as the refill moves them, saved nothing measurable). Returns 0, or -1 out of memory. */
static int fu_radix_pop(fu_radix *h, fu_entry *v, const fu_arc *arcs)
{
    if (h->b[0].size == 0) {
        int i = 1;
        while (h->b[i].size == 0)
            i++;
        fu_bucket *src = &h->b[i];
        uint64_t m = UINT64_MAX;
        for (int64_t t = 0; t < src->size; t++)
            if (src->a[t].k < m)
                m = src->a[t].k;
        h->last = m;
        int64_t count = src->size;
        src->size = 0;
        for (int64_t t = 0; t < count; t++) {
            fu_entry e = src->a[t];
            int b = fu_bucket_of(e.k, m);
            /* bound for bucket 0, it is among the next popped: its row, asked for now, comes
             * in while the refill goes on. Entries bound for other buckets are moved again
             * (~10 moves a pop on a skin): asking for their lines at every move cost more than
             * it hid (the search ~10% slower) */
            if (b == 0)
                __builtin_prefetch(arcs + e.start);
            if ((b == 0 ? fu_zero_push(&h->b[0], e) : fu_append(&h->b[b], e)))
                return -1;
        }
    }
    /* bucket 0 holds the least key now (the entries of bucket i that had it, at least one) */
    h->size--;
    *v = fu_zero_pop(&h->b[0]);
    return 0;
}

#define FU_SCANNED(bits, v) ((bits)[(v) >> 6] >> ((v)&63) & 1)

#define FU_PACK(NAME, IDX)                                                                      \
    static int NAME(int64_t n, const void *indptr_, const void *indices_, const double *data, \
                    fu_vertex *vs, fu_arc *arcs)                                               \
    {                                                                                           \
        const IDX *indptr = (const IDX *)indptr_;                                               \
        const IDX *indices = (const IDX *)indices_;                                             \
        int negative = 0;                                                                       \
        for (int64_t i = 0; i <= n; i++) {                                                      \
            vs[i].dist = INFINITY;                                                              \
            vs[i].start = (int64_t)indptr[i];                                                   \
        }                                                                                       \
        int64_t m = (int64_t)indptr[n] - (int64_t)indptr[0];                                    \
        const IDX *col = indices + indptr[0];                                                   \
        const double *w = data + indptr[0];                                                     \
        fu_arc *out = arcs + indptr[0];                                                         \
        for (int64_t e = 0; e < m; e++) {                                                       \
            out[e].j = (int64_t)col[e];                                                         \
            out[e].w = w[e];                                                                    \
            negative |= w[e] < 0.0;                                                             \
        }                                                                                       \
        return negative;                                                                        \
    }

FU_PACK(fu_pack_i32, int32_t)
FU_PACK(fu_pack_i64, int64_t)

/* Multi-source shortest-path forest over a CSR graph of n vertices: scipy's dijkstra(graph,
 * directed=True, indices=seeds, min_only=True, return_predecessors=True), the same distances,
 * predecessors and sources bit for bit (with one seed, also its min_only=False answer).
 * index_bytes: 4 or 8, the width of indptr and indices. Unreached vertices get dist inf,
 * pred_none, source_none (seeds: pred_none). Returns 0, or with the outputs undefined: -1 out
 * of memory; -2 a negative weight (scipy warns, and its search may scan a vertex twice: the
 * caller runs scipy); -3 a seed out of range; -4 another index width; -5 2^31 - 1 vertices or
 * more, or a marker outside 32 bits (the caller runs scipy). */
int64_t fu_dijkstra(int64_t n, const void *indptr, const void *indices, int64_t index_bytes, const double *data,
                    int64_t n_seeds, const int64_t *seeds, double *dist, int64_t *pred, int64_t *source,
                    int64_t pred_none, int64_t source_none)
{
    if (index_bytes != 4 && index_bytes != 8)
        return -4;
    for (int64_t k = 0; k < n_seeds; k++)
        if (seeds[k] < 0 || seeds[k] >= n)
            return -3;
    /* the entries hold vertex ids, degrees and the markers in 32 bits */
    if (n >= INT32_MAX || pred_none < INT32_MIN || pred_none > INT32_MAX || source_none < INT32_MIN ||
        source_none > INT32_MAX)
        return -5;
    int64_t first = index_bytes == 4 ? (int64_t)((const int32_t *)indptr)[0] : ((const int64_t *)indptr)[0];
    int64_t stop = index_bytes == 4 ? (int64_t)((const int32_t *)indptr)[n] : ((const int64_t *)indptr)[n];
    void *vs_block, *arcs_block;
    fu_vertex *vs = (fu_vertex *)fu_alloc_big((size_t)(n + 1) * sizeof(fu_vertex), &vs_block);
    fu_arc *arcs = (fu_arc *)fu_alloc_big((size_t)(stop > 0 ? stop : 1) * sizeof(fu_arc), &arcs_block);
    uint64_t *scanned = (uint64_t *)calloc((size_t)(n / 64 + 1), sizeof(uint64_t));
    fu_radix h;
    for (int b = 0; b < 65; b++) {
        h.b[b].a = NULL;
        h.b[b].size = h.b[b].cap = 0;
    }
    h.last = 0;
    h.size = 0;
    int64_t rc = 0;
    if (!vs || !arcs || !scanned || first < 0) {
        rc = -1;
        goto done;
    }
    if (index_bytes == 4 ? fu_pack_i32(n, indptr, indices, data, vs, arcs)
                         : fu_pack_i64(n, indptr, indices, data, vs, arcs)) {
        rc = -2;
        goto done;
    }
    for (int64_t i = 0; i < n; i++) {
        pred[i] = pred_none;
        source[i] = source_none;
    }
    /* a repeated seed: scipy pushes it twice and its second scan changes nothing; here the
     * second entry is stale (the same outputs) */
    for (int64_t k = 0; k < n_seeds; k++) {
        int64_t s = seeds[k];
        vs[s].dist = 0.0;
        if (fu_radix_push(&h, 0, s, vs[s].start, vs[s + 1].start, pred_none, s)) {
            rc = -1;
            goto done;
        }
    }
    while (h.size > 0) {
        fu_entry top;
        if (fu_radix_pop(&h, &top, arcs)) {
            rc = -1;
            goto done;
        }
        int64_t u = top.v;
        /* a vertex's live entry (its least key) comes out before any other of its entries:
         * an entry of a vertex already scanned is stale. The bits of the scanned vertices fit
         * in the core's cache; the vertex's record, which the test read before, does not */
        if (FU_SCANNED(scanned, u))
            continue;
        scanned[u >> 6] |= (uint64_t)1 << (u & 63);
        double du = fu_value(h.last);
        const fu_arc *row = arcs + top.start, *row_end = row + top.degree;
        int64_t su = top.source;
        pred[u] = top.pred;
        source[u] = su;
        /* a scanned neighbour is at most du away, so no arc improves it (next >= du, or NaN):
         * skipped without its record. The others' records, all asked for before the first
         * unpredictable test */
        for (const fu_arc *a = row; a < row_end; a++)
            if (!FU_SCANNED(scanned, a->j))
                __builtin_prefetch(vs + a->j);
        for (const fu_arc *a = row; a < row_end; a++) {
            if (FU_SCANNED(scanned, a->j))
                continue;
            double next = du + a->w;
            fu_vertex *t = vs + a->j;
            if (next <= INFINITY && t->dist > next) {
                t->dist = next;
                if (fu_radix_push(&h, fu_bits(next), a->j, t->start, t[1].start, u, su)) {
                    rc = -1;
                    goto done;
                }
            }
        }
    }
    for (int64_t i = 0; i < n; i++)
        dist[i] = vs[i].dist;
done:
    for (int b = 0; b < 65; b++)
        free(h.b[b].a);
    free(vs_block);
    free(arcs_block);
    free(scanned);
    return rc;
}

/* ---------------------------------------------------------------------------------------------
 * Nearest mesh points for core.closest (the snap of guide roots): a uniform grid instead of a
 * k-d tree over every skin point, which costs more to build than the few thousand queries it
 * serves. Distances are computed as scipy's cKDTree computes them (((dx*dx) + dy*dy) + dz*dz,
 * point minus query), so a nearest distance has its bits. Which of two points at the same
 * distance cKDTree returns depends on its tree: a query whose k-th and (k+1)-th nearest are
 * that close (or that is far from every point) is flagged, and the caller asks cKDTree. */

/* The bounding box (min x, y, z, max x, y, z) of n points; -1 if one is not finite. */
int64_t fu_bbox(int64_t n, const double *p, double *box)
{
    for (int d = 0; d < 3; d++) {
        box[d] = INFINITY;
        box[3 + d] = -INFINITY;
    }
    for (int64_t i = 0; i < n; i++)
        for (int d = 0; d < 3; d++) {
            double x = p[3 * i + d];
            if (!(x - x == 0.0))
                return -1;
            if (x < box[d])
                box[d] = x;
            if (x > box[3 + d])
                box[3 + d] = x;
        }
    return 0;
}

/* Points sorted by grid cell (counting sort): cell_start (ncells + 1), order (n); geom: origin
 * x, y, z, cell size h. Cells are numbered x fastest. */
void fu_grid_build(int64_t n, const double *p, const double *geom, const int64_t *dims, int64_t *cell_start,
                   int64_t *order, int64_t *cell_of)
{
    double inv_h = 1.0 / geom[3];
    int64_t ncells = dims[0] * dims[1] * dims[2];
    for (int64_t c = 0; c <= ncells; c++)
        cell_start[c] = 0;
    for (int64_t i = 0; i < n; i++) {
        int64_t cx = fu_grid_cell(p[3 * i], geom[0], inv_h, dims[0]);
        int64_t cy = fu_grid_cell(p[3 * i + 1], geom[1], inv_h, dims[1]);
        int64_t cz = fu_grid_cell(p[3 * i + 2], geom[2], inv_h, dims[2]);
        int64_t c = cx + dims[0] * (cy + dims[1] * cz);
        cell_of[i] = c;
        cell_start[c + 1]++;
    }
    for (int64_t c = 0; c < ncells; c++)
        cell_start[c + 1] += cell_start[c];
    /* stable: points of a cell in increasing id */
    for (int64_t i = 0; i < n; i++)
        order[cell_start[cell_of[i]]++] = i;
    for (int64_t c = ncells; c > 0; c--)
        cell_start[c] = cell_start[c - 1];
    cell_start[0] = 0;
}

/* keep the kk nearest of one cell's points in best (ascending; equal distances: lower id) */
static int64_t fu_scan_cell(int64_t t0, int64_t t1, const int64_t *order, const double *p, const double *x,
                            int64_t kk, int64_t have, int64_t *best_i, double *best_d)
{
    for (int64_t t = t0; t < t1; t++) {
        int64_t i = order[t];
        double s = fu_grid_d2(p, i, x);
        if (have == kk && !(s < best_d[kk - 1]))
            continue;
        int64_t at = have < kk ? have++ : kk - 1;
        while (at > 0 && (best_d[at - 1] > s || (best_d[at - 1] == s && best_i[at - 1] > i))) {
            best_d[at] = best_d[at - 1];
            best_i[at] = best_i[at - 1];
            at--;
        }
        best_d[at] = s;
        best_i[at] = i;
    }
    return have;
}

/* The k nearest points (k <= 16) of each query, nearest first: out_idx, out_d2 (nq, k).
 * flag[q] = 1 where the answer may not be cKDTree's: the k-th and (k+1)-th distances within
 * a relative 1e-9 (a tie, or a near one that cKDTree's pruning arithmetic could decide either
 * way; with ordered, any two of the k: their order is then the tree's too), a query that is
 * not finite, or one farther than max_ring cells from its k+1 nearest points, or whose search
 * met more than max_points points (a query far from the surface, or points bunched in a few
 * cells of a box stretched by outliers: the tree's answer is then the cheaper one). Writes
 * only rows [q0, q1). */
void fu_grid_knn(int64_t q0, int64_t q1, const double *queries, int64_t k, int64_t ordered, const double *p,
                 const double *geom, const int64_t *dims, const int64_t *cell_start, const int64_t *order,
                 int64_t max_ring, int64_t max_points, int64_t *out_idx, double *out_d2, uint8_t *flag)
{
    double h = geom[3], inv_h = 1.0 / h;
    int64_t kk = k + 1; /* the (k+1)-th tells whether the k-th is clear of ties */
    for (int64_t q = q0; q < q1; q++) {
        const double *x = queries + 3 * q;
        int64_t best_i[17];
        double best_d[17];
        int64_t have = 0, met = 0;
        flag[q] = 0;
        for (int64_t j = 0; j < k; j++) {
            out_idx[q * k + j] = -1;
            out_d2[q * k + j] = INFINITY;
        }
        if (!(x[0] - x[0] == 0.0 && x[1] - x[1] == 0.0 && x[2] - x[2] == 0.0)) {
            flag[q] = 1;
            continue;
        }
        int64_t c[3];
        for (int d = 0; d < 3; d++)
            c[d] = fu_grid_cell(x[d], geom[d], inv_h, dims[d]);
        for (int64_t r = 0;; r++) {
            if (r > max_ring || met > max_points) {
                flag[q] = 1;
                break;
            }
            int64_t lo[3], hi[3];
            for (int d = 0; d < 3; d++) {
                lo[d] = c[d] - r < 0 ? 0 : c[d] - r;
                hi[d] = c[d] + r >= dims[d] ? dims[d] - 1 : c[d] + r;
            }
            /* the cells at Chebyshev distance r from the query's cell */
            for (int64_t iz = lo[2]; iz <= hi[2]; iz++)
                for (int64_t iy = lo[1]; iy <= hi[1]; iy++) {
                    int64_t row = dims[0] * (iy + dims[1] * iz);
                    if (iz == c[2] - r || iz == c[2] + r || iy == c[1] - r || iy == c[1] + r) {
                        have = fu_scan_cell(cell_start[row + lo[0]], cell_start[row + hi[0] + 1], order, p, x, kk,
                                            have, best_i, best_d);
                        met += cell_start[row + hi[0] + 1] - cell_start[row + lo[0]];
                    } else {
                        if (c[0] - r >= 0) {
                            int64_t a = cell_start[row + c[0] - r], b = cell_start[row + c[0] - r + 1];
                            have = fu_scan_cell(a, b, order, p, x, kk, have, best_i, best_d);
                            met += b - a;
                        }
                        if (c[0] + r < dims[0]) {
                            int64_t a = cell_start[row + c[0] + r], b = cell_start[row + c[0] + r + 1];
                            have = fu_scan_cell(a, b, order, p, x, kk, have, best_i, best_d);
                            met += b - a;
                        }
                    }
                }
            /* every point outside the searched cells is at least this far (less a margin for
             * the rounding of the cell assignment) */
            double bound = INFINITY;
            for (int d = 0; d < 3; d++) {
                if (c[d] - r > 0) {
                    double g = x[d] - (geom[d] + (double)(c[d] - r) * h);
                    if (g < bound)
                        bound = g;
                }
                if (c[d] + r < dims[d] - 1) {
                    double g = (geom[d] + (double)(c[d] + r + 1) * h) - x[d];
                    if (g < bound)
                        bound = g;
                }
            }
            if (bound == INFINITY)
                break; /* the whole grid searched */
            bound -= 1e-6 * h;
            if (have == kk && bound > 0.0 && bound * bound > best_d[kk - 1] * (1.0 + 1e-9))
                break;
        }
        if (flag[q])
            continue;
        for (int64_t j = 0; j < k && j < have; j++) {
            out_idx[q * k + j] = best_i[j];
            out_d2[q * k + j] = best_d[j];
        }
        if (have == kk && !(best_d[k] > best_d[k - 1] * (1.0 + 1e-9)))
            flag[q] = 1;
        for (int64_t j = 1; ordered && j < have && j < kk; j++)
            if (!(best_d[j] > best_d[j - 1] * (1.0 + 1e-9)))
                flag[q] = 1;
    }
}

/* The ids of the triangles with a marked corner, ascending (np.flatnonzero of the test): the
 * count. */
int64_t fu_marked_triangles(int64_t n_tri, const int64_t *tri, const uint8_t *mark, int64_t *out)
{
    int64_t m = 0;
    for (int64_t t = 0; t < n_tri; t++)
        if (mark[tri[3 * t]] | mark[tri[3 * t + 1]] | mark[tri[3 * t + 2]])
            out[m++] = t;
    return m;
}

/* The (query row, triangle) pairs of closest._fan_pass: every candidate triangle with a corner
 * among the row's k near points, sorted by (row, triangle), each pair once (what sorting the
 * packed keys row * T + triangle and dropping repeats gives). start (n_points + 1) and list
 * (3 n_cand) are scratch. Returns the pair count, or -(count) - 1 when that is above cap
 * (nothing written: call again with room). */
int64_t fu_fan_pairs(int64_t n_rows, int64_t k, const int64_t *near, int64_t n_points, int64_t n_cand,
                     const int64_t *cand_tri, const int64_t *tri, int64_t *start, int64_t *list, int64_t cap,
                     int64_t *out_owner, int64_t *out_tri)
{
    for (int64_t v = 0; v <= n_points; v++)
        start[v] = 0;
    for (int64_t c = 0; c < n_cand; c++)
        for (int j = 0; j < 3; j++)
            start[tri[3 * cand_tri[c] + j] + 1]++;
    for (int64_t v = 0; v < n_points; v++)
        start[v + 1] += start[v];
    int64_t need = 0;
    for (int64_t i = 0; i < n_rows * k; i++)
        need += start[near[i] + 1] - start[near[i]];
    if (need > cap)
        return -need - 1;
    /* each point's triangles, ascending (candidates come ascending) */
    for (int64_t c = 0; c < n_cand; c++)
        for (int j = 0; j < 3; j++)
            list[start[tri[3 * cand_tri[c] + j]]++] = cand_tri[c];
    for (int64_t v = n_points; v > 0; v--)
        start[v] = start[v - 1];
    start[0] = 0;
    int64_t m = 0;
    for (int64_t i = 0; i < n_rows; i++) {
        int64_t first = m;
        for (int64_t j = 0; j < k; j++) {
            int64_t v = near[i * k + j];
            for (int64_t t = start[v]; t < start[v + 1]; t++)
                out_tri[m++] = list[t];
        }
        /* sort the row's triangles (a few dozen: insertion sort) and drop repeats */
        for (int64_t a = first + 1; a < m; a++) {
            int64_t x = out_tri[a], b = a;
            while (b > first && out_tri[b - 1] > x) {
                out_tri[b] = out_tri[b - 1];
                b--;
            }
            out_tri[b] = x;
        }
        int64_t w = first;
        for (int64_t a = first; a < m; a++)
            if (a == first || out_tri[a] != out_tri[w - 1])
                out_tri[w++] = out_tri[a];
        for (int64_t a = first; a < w; a++)
            out_owner[a] = i;
        m = w;
    }
    return m;
}

/* For pairs sorted by (owner, candidate): the index of each owner's best pair, least d2 first
 * (NaN after every number), then the earlier pair (np.lexsort((cand, d2, owner)) and the
 * first of each owner). Returns the number of owners. */
int64_t fu_fan_best(int64_t n_pairs, const int64_t *owner, const double *d2, int64_t *first)
{
    int64_t m = 0;
    for (int64_t a = 0; a < n_pairs;) {
        int64_t best = a;
        int64_t b = a + 1;
        for (; b < n_pairs && owner[b] == owner[a]; b++) {
            double x = d2[b], y = d2[best];
            if (x < y || (y != y && x == x))
                best = b;
        }
        first[m++] = best;
        a = b;
    }
    return m;
}
