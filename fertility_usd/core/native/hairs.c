/* hairs kernels of fertility_usd.core.native (see module.c for the rules every kernel keeps).
 *
 * fu_mesh_style: the MeshStyle GOP per hair (gops/mesh_style.py, its numpy block is the
 * reference, step for step). fu_pin_ends_f32: the layer's curve form written into a buffer
 * (usd/write.py _pinned_vt; core/curves.py pin_ends); fu_pin_ends_in_place_f32: the same form
 * made inside the buffer whose front holds the values (usd/write.py layer_points_buffer). */
#include <math.h>
#include <stdint.h>
#include <string.h>

/* core.frames.minimal_rotations on float32, one matrix scaled by w, row-major into R. */
static void minimal_rotation(const float *a, const float *b, float w, float *R)
{
    float sx = a[1] * b[2] - a[2] * b[1];
    float sy = a[2] * b[0] - a[0] * b[2];
    float sz = a[0] * b[1] - a[1] * b[0];
    float c = a[0] * b[0] + a[1] * b[1];
    c = c + a[2] * b[2];
    /* numpy compares the float32 c with -1.0 + 1e-9 in float32, where that is -1.0 exactly;
     * a NaN c is not ok either (the identity, as in numpy) */
    int ok = c > -1.0f;
    float k = ok ? 1.0f / (1.0f + c) : 0.0f;
    if (!ok)
        c = 1.0f;
    float wx = sx * w, wy = sy * w, wz = sz * w, wc = c * w;
    float kx = k * wx, ky = k * wy, kz = k * wz;
    R[0] = kx * sx + wc;
    R[1] = kx * sy - wz;
    R[2] = kx * sz + wy;
    R[3] = ky * sx + wz;
    R[4] = ky * sy + wc;
    R[5] = ky * sz - wx;
    R[6] = kz * sx - wy;
    R[7] = kz * sy + wx;
    R[8] = kz * sz + wc;
}

/* numpy's take/fancy index: negative indices count from the end; -1 when out of range */
static int64_t wrap_index(int64_t i, int64_t size)
{
    if (i < 0)
        i += size;
    return (i < 0 || i >= size) ? -1 : i;
}

/* _lift_first_segment for one hair (p: its C points, xyz interleaved, offsets from the root)
 * against one unit normal: at most two lifts, the second only if the first fell short. */
static void lift(float *p, int64_t C, const double *n, float min_elevation)
{
    for (int it = 0; it < 2; it++) {
        float d0 = p[3] - p[0], d1 = p[4] - p[1], d2 = p[5] - p[2];
        float length = d0 * d0 + d1 * d1;
        length = sqrtf(length + d2 * d2);
        double dn = (double)d0 * n[0] + (double)d1 * n[1];
        dn = dn + (double)d2 * n[2];
        double shortfall = (double)(min_elevation * length) - dn;
        if (!(shortfall > 0.0))
            return;
        double s = 1.05 * shortfall;
        float up0 = (float)(s * n[0]), up1 = (float)(s * n[1]), up2 = (float)(s * n[2]);
        for (int64_t c = 1; c < C; c++) {
            p[3 * c] = p[3 * c] + up0;
            p[3 * c + 1] = p[3 * c + 1] + up1;
            p[3 * c + 2] = p[3 * c + 2] + up2;
        }
    }
}

/* Hairs [0, n) of a block: out (n, C, 3) float32. offsets_g (G, 3, C) and normals_g (G, 3)
 * float32 are the guides; gi (n, 3) int64, gw (n, 3) float32 the weights; root_normal and
 * root_position (n, 3) float64; root_tri (n,) int64 into face_normals (T, 3) float64.
 * Returns 0, or 1 (nothing written) when an index is out of range: the caller then runs
 * numpy, which raises. */
int64_t fu_mesh_style(int64_t n, int64_t C, int64_t G, int64_t T, const float *offsets_g,
                      const float *normals_g, const int64_t *gi, const float *gw,
                      const double *root_normal, const double *root_position,
                      const int64_t *root_tri, const double *face_normals, double min_elevation,
                      float *out)
{
    float elevation = (float)min_elevation; /* numpy: the Python float times a float32 array */
    for (int64_t h = 0; h < n; h++) {
        if (wrap_index(root_tri[h], T) < 0)
            return 1;
        for (int k = 0; k < 3; k++)
            if (wrap_index(gi[3 * h + k], G) < 0)
                return 1;
    }
    for (int64_t h = 0; h < n; h++) {
        float nh[3] = {(float)root_normal[3 * h], (float)root_normal[3 * h + 1], (float)root_normal[3 * h + 2]};
        float R[3][9];
        const float *O[3];
        for (int k = 0; k < 3; k++) {
            int64_t g = wrap_index(gi[3 * h + k], G);
            minimal_rotation(normals_g + 3 * g, nh, gw[3 * h + k], R[k]);
            O[k] = offsets_g + 3 * C * g;
        }
        float *p = out + 3 * C * h;
        /* the nine products of the (3, 9) rotation block and the (9, C) offsets, summed in the
         * order guide, then coordinate (mesh_style's numpy steps) */
        const float *a0 = O[0], *a1 = O[0] + C, *a2 = O[0] + 2 * C;
        const float *b0 = O[1], *b1 = O[1] + C, *b2 = O[1] + 2 * C;
        const float *e0 = O[2], *e1 = O[2] + C, *e2 = O[2] + 2 * C;
        for (int i = 0; i < 3; i++) {
            const float *r = R[0] + 3 * i, *s = R[1] + 3 * i, *q = R[2] + 3 * i;
            for (int64_t c = 0; c < C; c++) {
                float acc = r[0] * a0[c];
                acc = acc + r[1] * a1[c];
                acc = acc + r[2] * a2[c];
                acc = acc + s[0] * b0[c];
                acc = acc + s[1] * b1[c];
                acc = acc + s[2] * b2[c];
                acc = acc + q[0] * e0[c];
                acc = acc + q[1] * e1[c];
                acc = acc + q[2] * e2[c];
                p[3 * c + i] = acc;
            }
        }
        lift(p, C, face_normals + 3 * wrap_index(root_tri[h], T), elevation);
        lift(p, C, root_normal + 3 * h, elevation);
        float r0 = (float)root_position[3 * h], r1 = (float)root_position[3 * h + 1], r2 = (float)root_position[3 * h + 2];
        for (int64_t c = 0; c < C; c++) {
            p[3 * c] = p[3 * c] + r0;
            p[3 * c + 1] = p[3 * c + 1] + r1;
            p[3 * c + 2] = p[3 * c + 2] + r2;
        }
    }
    return 0;
}

/* Rows [0, h) of values (h, c, width) float32 into out (h, c + 2 * phantoms, width): each
 * row's first and last value repeated phantoms more times (core.curves.pin_ends). */
void fu_pin_ends_f32(int64_t h, int64_t c, int64_t width, int64_t phantoms, const float *values,
                     float *out)
{
    int64_t row = c * width, k = (c + 2 * phantoms) * width;
    for (int64_t i = 0; i < h; i++) {
        const float *v = values + i * row;
        float *o = out + i * k;
        for (int64_t p = 0; p < phantoms; p++)
            memcpy(o + p * width, v, (size_t)width * sizeof(float));
        memcpy(o + phantoms * width, v, (size_t)row * sizeof(float));
        for (int64_t p = 0; p < phantoms; p++)
            memcpy(o + (phantoms + c + p) * width, v + (c - 1) * width, (size_t)width * sizeof(float));
    }
}

/* 1 if one of the count floats at v is not finite. Without a compare a value: a float's bits
 * less the sign, plus 2^23, reach 2^31 exactly when its exponent is all ones (inf, NaN), and
 * two floats side by side in one 64-bit word never carry into each other (at most 0x807fffff
 * each), so a pair costs three integer operations. */
static int any_not_finite(const float *v, int64_t count)
{
    uint64_t acc = 0;
    for (int64_t p = 0; p + 1 < count; p += 2) {
        uint64_t w;
        memcpy(&w, v + p, sizeof w);
        acc |= (w & 0x7fffffff7fffffffULL) + 0x0080000000800000ULL;
    }
    if (count & 1) {
        uint32_t u;
        memcpy(&u, v + count - 1, sizeof u);
        acc |= (uint64_t)((u & 0x7fffffffu) + 0x00800000u);
    }
    return (acc & 0x8000000080000000ULL) != 0;
}

/* fu_pin_ends_f32 inside one buffer: its front holds h rows of c values (width floats each);
 * each row moves to its place among rows of c + 2 * phantoms values, its first and last value
 * repeated phantoms more times. Rows go from the last to the first: row i's new place starts
 * at i * (c + 2 phantoms) * width, at or after the end of row i - 1's old one, so no row is
 * overwritten before it has moved. Copies only: the bits are pin_ends'. Each row is looked at
 * as it moves (in cache then): returns the first row holding a value that is not finite (NaN
 * or infinite), -1 when there is none, the writer's check of the points made on the way. */
int64_t fu_pin_ends_in_place_f32(int64_t h, int64_t c, int64_t width, int64_t phantoms, float *buf)
{
    int64_t row = c * width, k = (c + 2 * phantoms) * width, first_bad = -1;
    if (c == 0)
        return -1;
    for (int64_t i = h - 1; i >= 0; i--) {
        float *o = buf + i * k;
        if (phantoms)
            memmove(o + phantoms * width, buf + i * row, (size_t)row * sizeof(float));
        const float *first = o + phantoms * width, *last = o + phantoms * width + (c - 1) * width;
        if (any_not_finite(first, row))
            first_bad = i;
        for (int64_t p = 0; p < phantoms; p++) {
            memcpy(o + p * width, first, (size_t)width * sizeof(float));
            memcpy(o + (phantoms + c + p) * width, last, (size_t)width * sizeof(float));
        }
    }
    return first_bad;
}
