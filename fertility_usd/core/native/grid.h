/* The uniform grid over points that the nearest-point and ball searches share (dijkstra.c
 * builds and searches it, exact.c answers ball queries from it). */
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

#endif
