/* The uniform grid over points that the nearest-point and ball searches share (dijkstra.c
 * builds and searches it, exact.c answers ball queries from it; neighbours.c sums distances
 * the same way). */
#ifndef FU_GRID_H
#define FU_GRID_H
#include <stdint.h>

/* the grid cell along one axis of coordinate x, clamped into [0, dim) (NaN: cell 0) */
static inline int64_t fu_grid_cell(double x, double origin, double inv_h, int64_t dim)
{
    double c = (x - origin) * inv_h;
    if (!(c >= 0.0))
        return 0;
    if (c >= (double)dim)
        return dim - 1;
    return (int64_t)c;
}

/* squared distance from x (3,) to point i of p (n, 3), summed x, then y, then z: the k-d tree's
 * own order, so grid answers are bitwise the tree's */
static inline double fu_grid_d2(const double *p, int64_t i, const double *x)
{
    double dx = p[3 * i] - x[0];
    double dy = p[3 * i + 1] - x[1];
    double dz = p[3 * i + 2] - x[2];
    double s = dx * dx;
    s += dy * dy;
    s += dz * dz;
    return s;
}

#endif
