/* The skin's edge graph in CSR form from its sorted unique edges, by counting instead of sorting. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

/* core.graph.csr_layout for edges sorted by (lo, hi), lo <= hi, no repeats (checked: returns 1
 * when they are not, and the caller takes the general path). Row r holds first the edges
 * (lo, r) by increasing lo, then the edges (r, hi) in list order: scattering the edges in list
 * order gives both at once, the first kind already sorted because the list is.
 * indptr (n+1) int64; cols (2m) int32 when cols_int32 else int64; entry_edge (2m) int64.
 * Returns 0, 1 (not sorted), or -1 (out of memory). */
int64_t fu_csr_layout(const int64_t *edges, int64_t m, int64_t n, int64_t *indptr, void *cols, int64_t cols_int32,
                      int64_t *entry_edge) {
    for (int64_t e = 0; e < m; e++) {
        int64_t lo = edges[2 * e], hi = edges[2 * e + 1];
        if (lo > hi || lo < 0 || hi >= n) return 1;
        if (e > 0) {
            int64_t plo = edges[2 * e - 2], phi = edges[2 * e - 1];
            if (lo < plo || (lo == plo && hi <= phi)) return 1;
        }
    }
    int64_t *fill_down = (int64_t *)calloc((size_t)(n > 0 ? n : 1), sizeof(int64_t));
    int64_t *fill_up = (int64_t *)calloc((size_t)(n > 0 ? n : 1), sizeof(int64_t));
    if (!fill_down || !fill_up) { free(fill_down); free(fill_up); return -1; }
    for (int64_t e = 0; e < m; e++) { fill_up[edges[2 * e]]++; fill_down[edges[2 * e + 1]]++; }
    indptr[0] = 0;
    for (int64_t r = 0; r < n; r++) {
        int64_t down = fill_down[r], up = fill_up[r];
        indptr[r + 1] = indptr[r] + down + up;
        fill_down[r] = indptr[r];
        fill_up[r] = indptr[r] + down;
    }
    int32_t *c32 = (int32_t *)cols;
    int64_t *c64 = (int64_t *)cols;
    for (int64_t e = 0; e < m; e++) {
        int64_t lo = edges[2 * e], hi = edges[2 * e + 1];
        int64_t pu = fill_up[lo]++, pd = fill_down[hi]++;
        if (cols_int32) { c32[pu] = (int32_t)hi; c32[pd] = (int32_t)lo; }
        else { c64[pu] = hi; c64[pd] = lo; }
        entry_edge[pu] = e;
        entry_edge[pd] = e;
    }
    free(fill_down);
    free(fill_up);
    return 0;
}

/* core.graph._edge_lengths: sqrt(((0 + dx*dx) + dy*dy) + dz*dz), numpy's column order. Edges
 * [e0, e1) of (m, 2) int64 over (V, 3) points; returns the block's largest length (for the
 * caller's floor of zero lengths). */
double fu_edge_lengths(const double *points, const int64_t *edges, int64_t e0, int64_t e1, double *out) {
    double top = 0.0;
    for (int64_t e = e0; e < e1; e++) {
        const double *a = points + 3 * edges[2 * e], *b = points + 3 * edges[2 * e + 1];
        double s = 0.0, d;
        d = a[0] - b[0]; d *= d; s += d;
        d = a[1] - b[1]; d *= d; s += d;
        d = a[2] - b[2]; d *= d; s += d;
        s = sqrt(s);
        out[e] = s;
        if (s > top) top = s;
    }
    return top;
}

/* core.graph.edges_from_half_edges without the self-loops (the caller inserts those, rare):
 * the undirected edges (key >> 1, adjacent repeats dropped) of sorted half-edge keys, unpacked
 * into (E, 2) rows (lo, hi); edges NULL: only counted. Returns E. */
int64_t fu_edges_from_half_edges(const int64_t *keys, int64_t k, int64_t sh, int64_t *edges) {
    int64_t e = 0, mask = ((int64_t)1 << sh) - 1, prev = -1;
    for (int64_t i = 0; i < k; i++) {
        int64_t u = keys[i] >> 1;
        if (i > 0 && u == prev) continue;
        prev = u;
        if (edges) {
            edges[2 * e] = u >> sh;
            edges[2 * e + 1] = u & mask;
        }
        e++;
    }
    return e;
}
