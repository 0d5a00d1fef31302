/* exact kernels of fertility_usd.core.native (see module.c for the rules every kernel keeps):
 * the last pass of closest.closest_points_on_mesh, for the few queries the fans cannot vouch for. */
#include <math.h>
#include <stdint.h>

#include "grid.h"
#include <stdlib.h>

/* np.maximum: a NaN on either side wins */
static double fu_nan_max(double a, double b)
{
    if (a != a)
        return a;
    if (b != b)
        return b;
    return a >= b ? a : b;
}

/* The longest squared edge of triangles [t0, t1) (closest._reach's numpy steps: edges 01, 12,
 * 20, each (x^2 + y^2) + z^2, folded by np.maximum from 0). */
void fu_longest_edge2(int64_t t0, int64_t t1, const double *p, const int64_t *tri, double *out)
{
    for (int64_t t = t0; t < t1; t++) {
        const double *c[3] = {p + 3 * tri[3 * t], p + 3 * tri[3 * t + 1], p + 3 * tri[3 * t + 2]};
        double m = 0.0;
        for (int e = 0; e < 3; e++) {
            const double *u = c[e], *v = c[(e + 1) % 3];
            double x = u[0] - v[0], y = u[1] - v[1], z = u[2] - v[2];
            double s = x * x + y * y;
            s += z * z;
            m = fu_nan_max(m, s);
        }
        out[t] = m;
    }
}

static int fu_cmp_i64(const void *a, const void *b)
{
    int64_t x = *(const int64_t *)a, y = *(const int64_t *)b;
    return (x > y) - (x < y);
}

/* cKDTree.query_ball_point(queries, radius) for a few queries, from the grid of fu_grid_build
 * (dijkstra.c: geom, dims, cell_start, order): the ids of the points whose squared distance
 * ((dx^2 + dy^2) + dz^2, the tree's sum) is <= radius^2, ascending per query (the tree sorts
 * the lists of a multi-point query), as CSR: out_start (nq + 1), out_idx. flag[q] = 1 where
 * the tree's answer may differ: a query or radius not finite, or a point within a relative
 * 1e-9 of the radius (the tree's rectangle bounds, rounded, may take or leave it). Returns the
 * total count, or -(total) - 1 when that is above cap (out_idx not complete: call again with
 * room). */
int64_t fu_grid_ball(int64_t nq, const double *queries, const double *radius, const double *p, const double *geom,
                     const int64_t *dims, const int64_t *cell_start, const int64_t *order, int64_t cap,
                     int64_t *out_start, int64_t *out_idx, uint8_t *flag)
{
    double h = geom[3], inv_h = 1.0 / h;
    int64_t total = 0;
    for (int64_t q = 0; q < nq; q++) {
        const double *x = queries + 3 * q;
        double r = radius[q];
        int64_t first = total;
        out_start[q] = total;
        flag[q] = 0;
        if (!(x[0] - x[0] == 0.0 && x[1] - x[1] == 0.0 && x[2] - x[2] == 0.0 && r - r == 0.0)) {
            flag[q] = 1;
            continue;
        }
        double r2 = r * r, lo2 = r2 * (1.0 - 1e-9), hi2 = r2 * (1.0 + 1e-9);
        int64_t lo[3], hi[3];
        /* one more cell each side: the cells of x -/+ r, rounded, might miss a point on the border */
        for (int d = 0; d < 3; d++) {
            lo[d] = fu_grid_cell(x[d] - r, geom[d], inv_h, dims[d]) - 1;
            hi[d] = fu_grid_cell(x[d] + r, geom[d], inv_h, dims[d]) + 1;
            if (lo[d] < 0)
                lo[d] = 0;
            if (hi[d] > dims[d] - 1)
                hi[d] = dims[d] - 1;
        }
        for (int64_t iz = lo[2]; iz <= hi[2]; iz++)
            for (int64_t iy = lo[1]; iy <= hi[1]; iy++) {
                int64_t row = dims[0] * (iy + dims[1] * iz);
                for (int64_t t = cell_start[row + lo[0]]; t < cell_start[row + hi[0] + 1]; t++) {
                    int64_t i = order[t];
                    double s = fu_grid_d2(p, i, x);
                    if (s >= lo2 && s <= hi2)
                        flag[q] = 1;
                    if (s <= r2) {
                        if (total < cap)
                            out_idx[total] = i;
                        total++;
                    }
                }
            }
        if (total <= cap)
            qsort(out_idx + first, (size_t)(total - first), sizeof(int64_t), fu_cmp_i64);
    }
    out_start[nq] = total;
    return total <= cap ? total : -total - 1;
}

/* Centroids ((a + b) + c) / 3 and reaches (the largest centroid-to-corner distance: squared as
 * (x^2 + y^2) + z^2, corners a, b, c folded by np.maximum, then the root) of triangles
 * [t0, t1): closest._centroid_reach's numpy steps. centroid (T, 3), reach (T,). */
void fu_centroid_reach(int64_t t0, int64_t t1, const double *p, const int64_t *tri, double *centroid,
                       double *reach)
{
    for (int64_t t = t0; t < t1; t++) {
        const double *c[3] = {p + 3 * tri[3 * t], p + 3 * tri[3 * t + 1], p + 3 * tri[3 * t + 2]};
        double g[3];
        for (int d = 0; d < 3; d++) {
            g[d] = (c[0][d] + c[1][d] + c[2][d]) / 3.0;
            centroid[3 * t + d] = g[d];
        }
        double m = 0.0;
        for (int k = 0; k < 3; k++) {
            double x = c[k][0] - g[0], y = c[k][1] - g[1], z = c[k][2] - g[2];
            double s = x * x + y * y;
            s += z * z;
            m = k == 0 ? s : fu_nan_max(m, s);
        }
        reach[t] = sqrt(m);
    }
}
