/* Nearest neighbours within one small point set (a groom's guide roots), by a uniform grid:
 * exact, and without the k-d tree whose module costs more to import than the search does. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#include "grid.h"

/* The k smallest squared distances from q to the points of one grid cell, merged into best[k]
 * (ascending), by the k-d tree's own sum (fu_grid_d2), so that the distances are bitwise the
 * ones it returns. */
static void scan_cell(const double *p, const int64_t *order, int64_t lo, int64_t hi, const double *q,
                      double *best, int64_t k) {
    for (int64_t s = lo; s < hi; s++) {
        double d2 = fu_grid_d2(p, order[s], q);
        if (d2 >= best[k - 1]) continue;
        int64_t j = k - 1;
        while (j > 0 && best[j - 1] > d2) { best[j] = best[j - 1]; j--; }
        best[j] = d2;
    }
}

/* For each of the n points (n, 3), the (k+1)-th smallest distance to the n points (the point
 * itself included, at distance 0): out[i] = sqrt of it (inf when n <= k). cells_per_axis[3] and
 * lo[3], size: the grid (cells of edge `size` from `lo`); cell_start (ncells + 1) and order (n):
 * the points sorted by cell, made by the caller. Rows [row0, row1) only. Returns 0, or -1 when
 * out of memory. */
int64_t fu_kth_distance(const double *p, int64_t n, int64_t k, const int64_t *cells_per_axis,
                        const double *lo, double size, const int64_t *cell_start, const int64_t *order,
                        int64_t row0, int64_t row1, double *out) {
    int64_t kk = k + 1;
    double *best = (double *)malloc(sizeof(double) * (size_t)kk);
    if (!best) return -1;
    int64_t nx = cells_per_axis[0], ny = cells_per_axis[1], nz = cells_per_axis[2];
    int64_t rmax = nx > ny ? nx : ny;
    rmax = rmax > nz ? rmax : nz;
    for (int64_t i = row0; i < row1; i++) {
        const double *q = p + 3 * i;
        for (int64_t j = 0; j < kk; j++) best[j] = INFINITY;
        int64_t c[3];
        for (int a = 0; a < 3; a++) {
            int64_t v = (int64_t)floor((q[a] - lo[a]) / size);
            int64_t m = cells_per_axis[a];
            c[a] = v < 0 ? 0 : (v >= m ? m - 1 : v);
        }
        for (int64_t r = 0; r <= rmax; r++) {
            /* the shell of cells at Chebyshev distance r around the query's cell */
            for (int64_t x = c[0] - r; x <= c[0] + r; x++) {
                if (x < 0 || x >= nx) continue;
                for (int64_t y = c[1] - r; y <= c[1] + r; y++) {
                    if (y < 0 || y >= ny) continue;
                    int64_t on_face = (x == c[0] - r || x == c[0] + r || y == c[1] - r || y == c[1] + r);
                    for (int64_t z = c[2] - r; z <= c[2] + r; z += (on_face || r == 0) ? 1 : 2 * r) {
                        if (z < 0 || z >= nz) continue;
                        int64_t cell = (x * ny + y) * nz + z;
                        scan_cell(p, order, cell_start[cell], cell_start[cell + 1], q, best, kk);
                    }
                }
            }
            /* every point beyond this shell lies at least r cells away on some axis (less a
             * hair for the rounding of the cell a coordinate falls in) */
            double reach = (r > 0 ? (double)r - 1e-6 : 0.0) * size;
            if (best[kk - 1] <= reach * reach) break;
        }
        out[i] = sqrt(best[kk - 1]);
    }
    free(best);
    return 0;
}
