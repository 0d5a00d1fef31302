/* Polygon meshes into triangles (core.skin.triangulate): fans, in one pass over the faces. */
#include <stdint.h>

/* Face f with k = counts[f] corners starting at start, kept: triangles (start, start+j+1,
 * start+j+2) for j < k-2, in face order; left_handed swaps the last two corners. Writes
 * face_vertex (Tn, 3), triangles (Tn, 3) = indices[face_vertex], tri_face (Tn,), tri_fan (Tn,).
 * The caller sized Tn = sum over kept faces of k - 2. */
void fu_triangulate(const int64_t *counts, const uint8_t *keep, int64_t n_faces, const int64_t *indices,
                    int64_t left_handed, int64_t *face_vertex, int64_t *triangles, int64_t *tri_face,
                    int64_t *tri_fan) {
    int64_t start = 0, t = 0;
    for (int64_t f = 0; f < n_faces; f++) {
        int64_t k = counts[f];
        if (keep[f]) {
            for (int64_t j = 0; j + 2 < k; j++, t++) {
                int64_t a = start, b = start + j + 1, c = start + j + 2;
                if (left_handed) { int64_t s = b; b = c; c = s; }
                face_vertex[3 * t] = a; face_vertex[3 * t + 1] = b; face_vertex[3 * t + 2] = c;
                triangles[3 * t] = indices[a]; triangles[3 * t + 1] = indices[b]; triangles[3 * t + 2] = indices[c];
                tri_face[t] = f;
                tri_fan[t] = j;
            }
        }
        start += k;
    }
}
