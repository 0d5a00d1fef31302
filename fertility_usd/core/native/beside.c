/* beside kernels of fertility_usd.core.native (see module.c for the rules every kernel keeps).
 *
 * The work that runs beside the style mesh (hair counts, roots, smooth normals, the part plan,
 * the topology counts) and the hashes of core.sampling. Each function mirrors one numpy
 * counterpart in core/sampling.py, core/parts.py, core/skin.py, core/graph.py or
 * core/topology.py; the comments name it. Sorts are counting or radix sorts of integer keys:
 * where only the sorted values are used any correct sort gives numpy's array, and where an
 * order is used the key carries the index (ties by index, as numpy's stable sorts give). */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>

#define GOLDEN UINT64_C(0x9E3779B97F4A7C15)
#define MIX1 UINT64_C(0xBF58476D1CE4E5B9)
#define MIX2 UINT64_C(0x94D049BB133111EB)
/* 1 / 2**53: exact in a double, as sampling._INV_2_53 */
#define INV_2_53 (1.0 / 9007199254740992.0)

/* sampling.splitmix64 on one value (uint64 wraps as numpy's uint64 does) */
static inline uint64_t splitmix64(uint64_t x)
{
    uint64_t z = x + GOLDEN;
    z = (z ^ (z >> 30)) * MIX1;
    z = (z ^ (z >> 27)) * MIX2;
    return z ^ (z >> 31);
}

/* sampling.hash_u64 of one value under the stream key k = splitmix64(key ^ splitmix64(stream)) */
static inline uint64_t hash_k(uint64_t k, uint64_t v) { return splitmix64(splitmix64(v ^ k) + k); }

/* sampling.hash_uniform: the top 53 bits as a double in [0, 1) (both steps exact) */
static inline double uniform_k(uint64_t k, uint64_t v) { return (double)(hash_k(k, v) >> 11) * INV_2_53; }

/* hash_u64(key, values, stream) of int64 values (numpy casts them to uint64: two's complement) */
void fu_hash_u64(uint64_t k, const int64_t *values, int64_t n, uint64_t *out)
{
    for (int64_t i = 0; i < n; i++) out[i] = hash_k(k, (uint64_t)values[i]);
}

void fu_hash_uniform(uint64_t k, const int64_t *values, int64_t n, double *out)
{
    for (int64_t i = 0; i < n; i++) out[i] = uniform_k(k, (uint64_t)values[i]);
}

/* parts.proxy_mask: hash_uniform(...) < share, as numpy bools (one byte, 0 or 1) */
void fu_hash_below(uint64_t k, const int64_t *values, int64_t n, double share, uint8_t *out)
{
    for (int64_t i = 0; i < n; i++) out[i] = uniform_k(k, (uint64_t)values[i]) < share;
}

/* ------------------------------------------------------------------ radix sort */

#define DIGIT 11
#define BUCKETS (1 << DIGIT)

/* Sort n int64 keys in place by their bits [low, low + bits) taken as an unsigned number,
 * stably (LSD radix, 11-bit digits; a digit that every key shares is skipped). Returns 0, or
 * -1 when out of memory. */
static int radix_sort_bits(int64_t *keys, int64_t n, int low, int bits)
{
    if (n < 2) return 0;
    int passes = (bits + DIGIT - 1) / DIGIT;
    if (passes < 1) return 0;
    int64_t *tmp = (int64_t *)malloc((size_t)n * sizeof(int64_t));
    int64_t *count = (int64_t *)malloc((size_t)passes * BUCKETS * sizeof(int64_t));
    if (tmp == NULL || count == NULL) { free(tmp); free(count); return -1; }
    memset(count, 0, (size_t)passes * BUCKETS * sizeof(int64_t));
    for (int64_t i = 0; i < n; i++) {   /* every digit's histogram in one read */
        uint64_t k = (uint64_t)keys[i];
        for (int p = 0; p < passes; p++) count[p * BUCKETS + ((k >> (low + p * DIGIT)) & (BUCKETS - 1))]++;
    }
    int64_t *src = keys, *dst = tmp;
    for (int p = 0; p < passes; p++) {
        int64_t *c = count + (int64_t)p * BUCKETS;
        int shift = low + p * DIGIT, trivial = 0;
        int64_t at = 0;
        for (int b = 0; b < BUCKETS; b++) {
            int64_t m = c[b];
            if (m == n) trivial = 1;
            c[b] = at;
            at += m;
        }
        if (trivial) continue;
        for (int64_t i = 0; i < n; i++) {
            int64_t k = src[i];
            dst[c[((uint64_t)k >> shift) & (BUCKETS - 1)]++] = k;
        }
        int64_t *t = src; src = dst; dst = t;
    }
    if (src != keys) memcpy(keys, src, (size_t)n * sizeof(int64_t));
    free(tmp);
    free(count);
    return 0;
}

/* Sort n non-negative int64 keys below 2**(low + bits) in place, whose bits below low already
 * ascend in the input order (np.sort's result then: a stable sort on the upper bits alone
 * orders the whole keys, and equal keys are indistinguishable). 0, or -1 when out of memory. */
int64_t fu_sort_keys(int64_t *keys, int64_t n, int64_t low, int64_t bits)
{
    return radix_sort_bits(keys, n, (int)low, (int)bits);
}

/* ascending int64 keys[0..n): insertion sort for the short runs a counting sort leaves (a
 * point's edges, a bucket of hashes), qsort for a long one */
static int cmp_i64(const void *x, const void *y)
{
    int64_t a = *(const int64_t *)x, b = *(const int64_t *)y;
    return (a > b) - (a < b);
}

static void sort_short(int64_t *k, int64_t n)
{
    if (n > 32) { qsort(k, (size_t)n, sizeof(int64_t), cmp_i64); return; }
    for (int64_t i = 1; i < n; i++) {
        int64_t v = k[i], j = i;
        while (j > 0 && k[j - 1] > v) { k[j] = k[j - 1]; j--; }
        k[j] = v;
    }
}

/* ------------------------------------------------------------------ sampling */

/* sampling._triangle_offsets: the rank of every triangle in the order of the high 32 bits of
 * its hash (ties by triangle: the order of two stable passes over 16-bit digits), then
 * u = frac(rank / phi + shift). 0, or -1 when out of memory. */
int64_t fu_triangle_offsets(uint64_t k0, int64_t T, double inv_phi, double shift, double *u)
{
    if (T <= 0) return 0;
    int tb = 1;
    while (tb < 63 && (INT64_C(1) << tb) < T) tb++;
    if (tb + 32 > 63) return -2;
    /* one pass by the top d bits of the hash (buckets of ~16), then each bucket in order by
     * its whole key (high << tb) | t: the order of (high, t), the two stable passes' order */
    int d = tb - 4;
    if (d < 4) d = 4;
    if (d > 20) d = 20;
    int64_t nb = INT64_C(1) << d;
    int64_t *key = (int64_t *)malloc((size_t)T * sizeof(int64_t));
    int64_t *out = (int64_t *)malloc((size_t)T * sizeof(int64_t));
    int64_t *at = (int64_t *)calloc((size_t)nb + 1, sizeof(int64_t));
    if (!key || !out || !at) { free(key); free(out); free(at); return -1; }
    int top = tb + 32 - d;
    for (int64_t t = 0; t < T; t++) {
        int64_t k = (int64_t)(((hash_k(k0, (uint64_t)t) >> 32) << tb) | (uint64_t)t);
        key[t] = k;
        at[(k >> top) + 1]++;
    }
    for (int64_t i = 0; i < nb; i++) at[i + 1] += at[i];
    for (int64_t t = 0; t < T; t++) out[at[key[t] >> top]++] = key[t];
    int64_t start = 0;
    for (int64_t i = 0; i < nb; i++) {   /* at[i] is now bucket i's end */
        sort_short(out + start, at[i] - start);
        start = at[i];
    }
    int64_t mask = (INT64_C(1) << tb) - 1;
    for (int64_t i = 0; i < T; i++) {
        double v = (double)i * inv_phi;   /* rank * _INV_PHI, then += shift, then - floor */
        v = v + shift;
        u[out[i] & mask] = v - floor(v);
    }
    free(key); free(out); free(at);
    return 0;
}

/* sampling.sample_points (and roots_at's ids, when ids is not NULL) for rows [s, e):
 * r = hash_uniform(t) + j * a; r -= floor(r); b0 = 1 - sqrt(r1), b1 = sqrt(r1) (1 - r2),
 * b2 = sqrt(r1) r2; ids = j * T + t. */
void fu_sample_points(uint64_t k1, uint64_t k2, const int64_t *tri, const int64_t *j, int64_t s, int64_t e,
                      double a1, double a2, int64_t T, double *bary, int64_t *ids)
{
    for (int64_t i = s; i < e; i++) {
        uint64_t t = (uint64_t)tri[i];
        double jf = (double)j[i];
        double r1 = uniform_k(k1, t);
        double r2 = uniform_k(k2, t);
        r1 = r1 + jf * a1;
        r2 = r2 + jf * a2;
        r1 = r1 - floor(r1);
        r2 = r2 - floor(r2);
        double q = sqrt(r1);
        bary[3 * i] = 1.0 - q;
        bary[3 * i + 1] = q * (1.0 - r2);
        bary[3 * i + 2] = q * r2;
        if (ids) ids[i] = j[i] * T + tri[i];
    }
}

/* ------------------------------------------------------------------ parts */

/* parts.part_hairs after its searchsorted: triangles first..last-1 (order, starts) cover hairs
 * [a, b); hair h of triangle u is (order[u], h - starts[u]), written at row h - a. */
void fu_part_hairs(const int64_t *order, const int64_t *starts, int64_t first, int64_t last, int64_t a,
                   int64_t b, int64_t *tri, int64_t *j)
{
    for (int64_t u = first; u < last; u++) {
        int64_t lo = starts[u] > a ? starts[u] : a;
        int64_t hi = starts[u + 1] < b ? starts[u + 1] : b;
        int64_t t = order[u], s = starts[u];
        for (int64_t h = lo; h < hi; h++) { tri[h - a] = t; j[h - a] = h - s; }
    }
}

/* ------------------------------------------------------------------ skin normals */

/* skin.vertex_normals from the area vectors w (T, 3): per point and axis the sums of
 * np.bincount over corner 0, then + corner 1's, then + corner 2's (each in triangle order,
 * from 0.0), then length = x*x + y*y + z*z, sqrt, and n / length where length > 0 else 0.
 * out (V, 3); acc (V, 3) scratch. */
void fu_vertex_normals(const int64_t *triangles, const double *w, int64_t T, int64_t V, double *out, double *acc)
{
    memset(out, 0, (size_t)V * 3 * sizeof(double));
    for (int64_t t = 0; t < T; t++) {
        const double *wt = w + 3 * t;
        double *o = out + 3 * triangles[3 * t];
        o[0] += wt[0]; o[1] += wt[1]; o[2] += wt[2];
    }
    for (int k = 1; k < 3; k++) {
        memset(acc, 0, (size_t)V * 3 * sizeof(double));
        for (int64_t t = 0; t < T; t++) {
            const double *wt = w + 3 * t;
            double *o = acc + 3 * triangles[3 * t + k];
            o[0] += wt[0]; o[1] += wt[1]; o[2] += wt[2];
        }
        for (int64_t i = 0; i < 3 * V; i++) out[i] = out[i] + acc[i];
    }
    for (int64_t v = 0; v < V; v++) {
        double *o = out + 3 * v;
        double len = o[0] * o[0];
        len = len + o[1] * o[1];
        len = len + o[2] * o[2];
        len = sqrt(len);
        if (len > 0) { o[0] = o[0] / len; o[1] = o[1] / len; o[2] = o[2] / len; }
        else { o[0] = 0.0; o[1] = 0.0; o[2] = 0.0; }
    }
}

/* Skin.smooth_normals_at for rows [s, e): the vertex normals N (V, 3) interpolated
 * (b0 N[c0], + b1 N[c1], + b2 N[c2]) and divided by their length; rows shorter than 1e-12 are
 * divided by 1 and flagged in bad (the caller puts the face normal there). Returns the count
 * of flagged rows. */
int64_t fu_smooth_normals(const int64_t *triangles, const double *N, const int64_t *tri, const double *bary,
                          int64_t s, int64_t e, double *out, uint8_t *bad)
{
    int64_t n_bad = 0;
    for (int64_t i = s; i < e; i++) {
        const int64_t *c = triangles + 3 * tri[i];
        const double *b = bary + 3 * i;
        const double *p0 = N + 3 * c[0], *p1 = N + 3 * c[1], *p2 = N + 3 * c[2];
        double n[3];
        for (int k = 0; k < 3; k++) {
            double v = b[0] * p0[k];
            v = v + b[1] * p1[k];
            n[k] = v + b[2] * p2[k];
        }
        double len = n[0] * n[0];
        len = len + n[1] * n[1];
        len = len + n[2] * n[2];
        len = sqrt(len);
        uint8_t flag = len < 1e-12;
        if (flag) { len = 1.0; n_bad++; }
        bad[i] = flag;
        out[3 * i] = n[0] / len;
        out[3 * i + 1] = n[1] / len;
        out[3 * i + 2] = n[2] / len;
    }
    return n_bad;
}

/* ------------------------------------------------------------------ topology */

/* One counting sort by the low end of keys[0..n) (all below V << lshift) from src into keys,
 * then each point's few keys sorted in place. 0, or -1 when out of memory. */
static int sort_by_point(const int64_t *src, int64_t n, int64_t V, int lshift, int64_t *keys)
{
    int64_t *at = (int64_t *)calloc((size_t)V + 1, sizeof(int64_t));
    if (at == NULL) return -1;
    for (int64_t i = 0; i < n; i++) at[(src[i] >> lshift) + 1]++;
    for (int64_t v = 0; v < V; v++) at[v + 1] += at[v];
    for (int64_t i = 0; i < n; i++) keys[at[src[i] >> lshift]++] = src[i];
    int64_t start = 0;   /* at[v] is now point v's end */
    for (int64_t v = 0; v < V; v++) {
        sort_short(keys + start, at[v] - start);
        start = at[v];
    }
    free(at);
    return 0;
}

/* graph.sorted_half_edges: every half-edge a -> b (corner k to k + 1, a != b) as the key
 * ((min << sh) | max) << 1 | (a < b), sorted: the same array as a full sort. The keys are made
 * in triangle order; when consecutive triangles jump far between points (a shuffled mesh), a
 * first pass into at most 4096 ranges of points (few write streams) keeps the sort by point
 * of each range in cache. keys has room for 3T; returns how many were written (-1 when out of
 * memory, -2 for a corner outside [0, V): numpy's counterpart packs such keys anyway). */
int64_t fu_sorted_half_edges(const int64_t *triangles, int64_t T, int64_t V, int64_t sh, int64_t *keys)
{
    int64_t n = 0, jumps = 0, prev = 0;
    for (int64_t t = 0; t < T; t++) {
        for (int k = 0; k < 3; k++)
            if ((uint64_t)triangles[3 * t + k] >= (uint64_t)V) return -2;
        int64_t c = triangles[3 * t], d = c - prev;
        jumps += d > 4096 || d < -4096;
        prev = c;
    }
    /* coherent (fewer than 5% far jumps): one counting sort by point straight from the
     * triangles; else ranges of 2**cs points first */
    int cs = jumps * 20 < T ? 0 : (sh > 12 ? (int)sh - 12 : 0);
    int lshift = (int)sh + 1;
    int64_t *tmp = NULL;
    if (cs > 0 && (tmp = (int64_t *)malloc((size_t)(3 * T) * sizeof(int64_t))) == NULL) return -1;
    int64_t nb = ((V - 1) >> cs) + 1;
    int64_t *at = (int64_t *)calloc((size_t)nb + 1, sizeof(int64_t));
    if (at == NULL) { free(tmp); return -1; }   /* free(NULL) is a no-op */
    for (int k = 0; k < 3; k++) {
        int k1 = (k + 1) % 3;
        for (int64_t t = 0; t < T; t++) {
            int64_t a = triangles[3 * t + k], b = triangles[3 * t + k1];
            if (a != b) at[((a < b ? a : b) >> cs) + 1]++;
        }
    }
    for (int64_t i = 0; i < nb; i++) at[i + 1] += at[i];
    n = at[nb];
    for (int k = 0; k < 3; k++) {
        int k1 = (k + 1) % 3;
        for (int64_t t = 0; t < T; t++) {
            int64_t a = triangles[3 * t + k], b = triangles[3 * t + k1];
            if (a == b) continue;
            int64_t lo = a < b ? a : b, hi = a < b ? b : a;
            (cs ? tmp : keys)[at[lo >> cs]++] = (((lo << sh) | hi) << 1) | (int64_t)(a < b);
        }
    }
    if (cs == 0) {   /* at[v] is now point v's end */
        int64_t start = 0;
        for (int64_t v = 0; v < V; v++) {
            sort_short(keys + start, at[v] - start);
            start = at[v];
        }
        free(at);
        return n;
    }
    /* at[r] is now range r's end: each range by point, its keys shifted to points from 0 */
    int64_t start = 0;
    for (int64_t r = 0; r < nb && start < n; r++) {
        int64_t end = at[r], first = r << cs;
        int64_t span = (first + (INT64_C(1) << cs) < V ? INT64_C(1) << cs : V - first);
        for (int64_t i = start; i < end; i++) tmp[i] -= first << lshift;
        if (sort_by_point(tmp + start, end - start, span, lshift, keys + start) != 0) { free(at); free(tmp); return -1; }
        for (int64_t i = start; i < end; i++) keys[i] += first << lshift;
        start = end;
    }
    free(at);
    free(tmp);
    return n;
}

/* topology_counts over sorted half-edge keys: runs of keys whose neighbours differ by xor <= 1
 * are one edge; out[0] the edges of more than two half-edges, out[1] those of exactly two
 * whose direction bits are equal. */
void fu_edge_runs(const int64_t *keys, int64_t n, int64_t *out)
{
    int64_t non_manifold = 0, inconsistent = 0;
    int64_t i = 0;
    while (i < n) {
        int64_t j = i + 1;
        while (j < n && (keys[j] ^ keys[j - 1]) <= 1) j++;
        int64_t cnt = j - i;
        if (cnt > 2) non_manifold++;
        else if (cnt == 2 && (keys[i] & 1) == (keys[i + 1] & 1)) inconsistent++;
        i = j;
    }
    out[0] = non_manifold;
    out[1] = inconsistent;
}

/* topology._duplicate_points: points (V, 3) whose coordinates (with -0.0 as 0.0) equal an
 * earlier point's, each extra copy counted. An open-addressing table on the same hash of the
 * coordinate bits; a slot matches only on equal coordinates, so hash collisions between
 * different points never change the count. -1 when out of memory. */
int64_t fu_duplicate_points(const double *points, int64_t V)
{
    if (V < 2) return 0;
    int64_t size = 1;
    while (size < 2 * V) size <<= 1;
    int64_t *slot = (int64_t *)malloc((size_t)size * sizeof(int64_t));
    if (slot == NULL) return -1;
    for (int64_t i = 0; i < size; i++) slot[i] = -1;
    int64_t mask = size - 1, dup = 0;
    for (int64_t v = 0; v < V; v++) {
        double x = points[3 * v] + 0.0, y = points[3 * v + 1] + 0.0, z = points[3 * v + 2] + 0.0;
        uint64_t bx, by, bz;
        memcpy(&bx, &x, 8); memcpy(&by, &y, 8); memcpy(&bz, &z, 8);
        uint64_t h = splitmix64(splitmix64(splitmix64(bx) ^ by) ^ bz);
        int64_t at = (int64_t)(h & (uint64_t)mask);
        for (;;) {
            int64_t o = slot[at];
            if (o < 0) { slot[at] = v; break; }
            const double *q = points + 3 * o;
            if (q[0] + 0.0 == x && q[1] + 0.0 == y && q[2] + 0.0 == z) { dup++; break; }
            at = (at + 1) & mask;
        }
    }
    free(slot);
    return dup;
}

/* ------------------------------------------------------------------ per triangle */

/* Skin.face_normals: the area vectors n (T, 3) divided by length = 2 * area, where length > 0
 * (else a zero row). */
void fu_face_normals(const double *n, const double *areas, int64_t T, double *out)
{
    for (int64_t t = 0; t < T; t++) {
        double len = 2.0 * areas[t];
        for (int k = 0; k < 3; k++) out[3 * t + k] = len > 0 ? n[3 * t + k] / len : 0.0;
    }
}

/* sampling.triangle_counts after the offsets u: counts = floor(density * area + u) as int64,
 * or -1 - t for the first triangle t whose expected count is not below 2**31 - 1 (NaN and inf
 * too), which the caller reports. */
int64_t fu_triangle_counts(const double *areas, const double *u, int64_t T, double density, int64_t *counts)
{
    for (int64_t t = 0; t < T; t++) {
        double e = density * areas[t];
        if (!(e < 2147483647.0)) return -1 - t;
        counts[t] = (int64_t)floor(e + u[t]);
    }
    return 0;
}

/* parts.morton_keys of finite points (Q, 3) after their bounds: q = (p - lo) * scale per axis,
 * clipped to [0, 1023] and truncated, spread to every third bit (x the most significant). */
static uint64_t spread10(uint64_t v)
{
    uint64_t r = 0;
    for (int b = 0; b < 10; b++) r |= ((v >> b) & 1) << (3 * b);
    return r;
}

void fu_morton_keys(const double *p, int64_t Q, const double *lo, const double *scale, uint64_t *key)
{
    uint64_t table[1024];
    for (int i = 0; i < 1024; i++) table[i] = spread10((uint64_t)i);
    for (int64_t i = 0; i < Q; i++) {
        uint64_t c[3];
        for (int k = 0; k < 3; k++) {
            double q = p[3 * i + k] - lo[k];
            q = q * scale[k];
            if (q < 0.0) q = 0.0;          /* np.clip: NaN stays NaN (never here: finite points) */
            if (q > 1023.0) q = 1023.0;
            c[k] = table[(int64_t)q];
        }
        key[i] = (c[0] << 2) | (c[1] << 1) | c[2];
    }
}

/* skin.area_vectors for triangles [s, e): u = p1 - p0, v = p2 - p0, w_k = u_k1 v_k2 - u_k2 v_k1
 * (k1 = k + 1, k2 = k + 2 mod 3), as the column arithmetic of skin._area_block. */
void fu_area_vectors(const double *points, const int64_t *triangles, int64_t s, int64_t e, double *out)
{
    for (int64_t t = s; t < e; t++) {
        const double *a = points + 3 * triangles[3 * t];
        const double *b = points + 3 * triangles[3 * t + 1];
        const double *c = points + 3 * triangles[3 * t + 2];
        double u[3], v[3];
        for (int k = 0; k < 3; k++) { u[k] = b[k] - a[k]; v[k] = c[k] - a[k]; }
        for (int k = 0; k < 3; k++) {
            int k1 = (k + 1) % 3, k2 = (k + 2) % 3;
            double x = u[k1] * v[k2];
            double y = u[k2] * v[k1];
            out[3 * t + k] = x - y;
        }
    }
}
