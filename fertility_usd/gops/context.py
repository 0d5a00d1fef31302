"""What a GOP may read besides the fur: the skin, the seed, skin primvars and cached helpers.

Per-hair randomness comes from :meth:`GroomContext.random`, a hash of
``(groom seed, operator name, stream, hair id)``: never from array position, so changing the
density (which adds hairs), another operator, or the order of hairs does not reshuffle a hair's
random values.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from fertility_usd.core import sampling
from fertility_usd.core.threads import requested_workers, worker_count
from fertility_usd.errors import FertilityError, UsageError


@dataclass(eq=False)
class GroomContext:
    """Shared read-only inputs of one groom evaluation.

    ``primvars``: name -> per-point ``(V,)`` or per-triangle-corner ``(T, 3)`` array over the
    triangulated skin. ``style``: the style-mesh result, if any. ``graph``: the skin's edge graph
    (CSR ``(V, V)``), built on first use if not given. ``in_place``: operators may overwrite the
    incoming fur's arrays instead of allocating new ones (the pipeline sets it when it owns the
    fur; the default keeps every GOP a pure function). ``threads``: workers for the operators'
    chunk loops (default: ``FERTILITY_THREADS`` or the core count). ``maps``: what turns a
    painted map (``registry.MapRef``) into values at points of the skin: an object whose
    ``field(spec)`` gives a ``maps.field.MapField`` (the pipeline's, over the skin's UVs).
    """

    skin: object
    seed: int = 0
    primvars: dict = field(default_factory=dict)
    style: object = None
    graph: object = None
    in_place: bool = False
    threads: int | None = None
    #: per-step data for a groom grown part by part (``pipeline.grow_parts``): step index -> plan
    plans: dict | None = None
    #: the index in the chain of the step running now (set by ``registry.run_chain``)
    step: int | None = None
    maps: object = None
    _cache: dict = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ primvars
    def primvar(self, name: str) -> np.ndarray:
        """The skin primvar ``name`` as ``(V,)`` or ``(T, 3)`` float64; UsageError if unknown."""
        if name not in self.primvars:
            have = ", ".join(sorted(self.primvars)) or "(none)"
            raise UsageError(f"{self.skin.name}: no primvar {name!r} on the skin; available: {have}")
        a = np.asarray(self.primvars[name], dtype=np.float64)
        V, T = self.skin.n_points, self.skin.n_triangles
        if a.shape == (V, 1):
            a = a[:, 0]
        if a.shape not in ((V,), (T, 3)):
            raise UsageError(f"{self.skin.name}: primvar {name!r} has shape {a.shape}; a GOP needs one "
                             f"value per point ({V},) or per triangle corner ({T}, 3)")
        return a

    def map_field(self, ref):
        """The ``maps.field.MapField`` of a ``registry.MapRef``; UsageError without maps."""
        if self.maps is None:
            raise UsageError(f"{ref.name}: painted maps need the skin's UVs; this evaluation has none")
        return self.maps.field(ref.spec)

    def hair_values(self, fur, name) -> np.ndarray:
        """``(H,)`` primvar ``name`` interpolated at every hair root (barycentric), or a painted
        map (a ``registry.MapRef``) sampled at every root's UV."""
        if not isinstance(name, str):
            return self.map_field(name).at(fur.root_tri, fur.root_bary).astype(np.float64)
        a = self.primvar(name)
        if a.ndim == 1:
            return self.skin.evaluate(fur.root_tri, fur.root_bary, a[:, None])[:, 0]
        return np.einsum("hk,hk->h", a[fur.root_tri], fur.root_bary)

    # ------------------------------------------------------------------ randomness
    def key(self, gop: str, stream: int = 0) -> int:
        return sampling.key_of("fertility.gop", int(self.seed), gop, int(stream))

    def random(self, gop: str, ids: np.ndarray, stream: int = 0) -> np.ndarray:
        """``(H,)`` uniforms in ``[0, 1)`` hashed from ``(seed, gop, stream, hair id)``."""
        return sampling.hash_uniform(self.key(gop, stream), ids)

    # ------------------------------------------------------------------ graph / geodesics
    def edge_graph(self):
        """The skin's edge graph, CSR ``(V, V)`` of edge lengths (built once, cached).

        Triangle edges plus the "across the quad" edges between the opposite corners of
        neighbouring triangles (``core.graph``), which keep edge paths close to surface distance.
        """
        if self.graph is None:
            from fertility_usd.core import graph as graph_mod  # scipy: not needed to plan a groom

            sk = self.skin
            edges = np.concatenate([graph_mod.unique_edges(sk.triangles, sk.n_points),
                                    graph_mod.opposite_vertex_edges(sk.triangles, sk.n_points)])
            self.graph = graph_mod.edge_graph(sk.points, edges)
        return self.graph

    def colour_vertices(self, seed_vertices: np.ndarray):
        """Geodesic Voronoi colouring: ``(label (V,) int64 into seeds or -1, dist (V,))``."""
        from fertility_usd.core import geodesic

        return geodesic.colour_vertices(self.edge_graph(), np.asarray(seed_vertices, np.int64))

    # ------------------------------------------------------------------ rays
    def ray_scene(self):
        """One embreex scene of the skin (float32 points, int32 triangles), built once."""
        if "ray_scene" not in self._cache:
            try:
                from embreex import rtcore_scene, mesh_construction
            except ImportError as exc:  # e.g. Linux aarch64: no wheel
                raise FertilityError(
                    "the Collide operator needs embreex (Embree ray casting), which is not installed "
                    f"or has no build for this platform ({exc}); drop Collide from the groom or "
                    "install embreex") from None
            scene = rtcore_scene.EmbreeScene()
            mesh_construction.TriangleMesh(scene, np.ascontiguousarray(self.skin.points, np.float32),
                                           np.ascontiguousarray(self.skin.triangles, np.int32))
            self._cache["ray_scene"] = scene
        return self._cache["ray_scene"]


def straight_fur(skin, roots, length=1.0, n_points: int = 16, width: float = 0.01):
    """Straight fur along the smooth skin normal: a starting point for GOPs, tests, benchmarks.

    ``roots`` is a ``core.sampling.Roots``; ``length`` a scalar or ``(H,)``.
    """
    from fertility_usd.gops.fur import Fur

    H = roots.count
    pos = skin.evaluate(roots.tri, roots.bary)
    nrm = skin.smooth_normals_at(roots.tri, roots.bary)
    t = np.linspace(0.0, 1.0, int(n_points))
    L = np.asarray(length, np.float64).reshape(-1, 1, 1) if np.ndim(length) else float(length)
    points = (pos[:, None, :] + (nrm[:, None, :] * t[None, :, None]) * L).astype(np.float32)
    return Fur(ids=roots.ids, root_tri=roots.tri, root_bary=roots.bary, root_position=pos,
               root_normal=nrm, points=points, widths=np.full((H, int(n_points)), float(width), np.float32),
               guide_indices=np.full((H, 3), -1, np.int64), guide_weights=np.zeros((H, 3)))


# ---------------------------------------------------------------------- helpers for operators

#: hairs per chunk inside operators: bounded, cache-sized temporaries (~CHUNK * C * 3 doubles)
CHUNK = 1 << 12


def default_threads() -> int:
    """Worker threads for chunk loops: ``FERTILITY_THREADS`` or the core count (at most 8)."""
    return worker_count()


#: chunk sizes from which a chunk loop is worth spreading over threads by default
PARALLEL_CHUNK = 1 << 14


def for_chunks(n: int, fn, threads: int | None = None, size: int = CHUNK) -> None:
    """Call ``fn(start, stop)`` over row ranges covering ``n`` rows, on a few threads.

    numpy releases the GIL inside its loops, so disjoint chunks can run in parallel; ``fn`` must
    only write rows ``start:stop`` of shared outputs. Results do not depend on the thread count.

    ``threads=None`` picks: the core count for chunks of at least ``PARALLEL_CHUNK`` rows, one
    thread below. Measured on 2 cores (``benchmarks/bench_chain.py``): loops of many small
    numpy operations (Curl, Frizz, Width on 4096-hair chunks) run up to 2x *slower* on two
    threads, which hand the GIL back and forth between every operation; only blocks of a few
    large operations (MeshStyle's batched products) gain. ``FERTILITY_THREADS`` or an explicit
    ``threads`` overrides.
    """
    ranges = list(chunks(n, size))
    if threads is None:
        threads = default_threads() if (requested_workers() or size >= PARALLEL_CHUNK) else 1
    threads = int(threads)
    if threads <= 1 or len(ranges) < 2:
        for a, b in ranges:
            fn(a, b)
        return
    with ThreadPoolExecutor(max_workers=min(threads, len(ranges))) as pool:
        for f in [pool.submit(fn, a, b) for a, b in ranges]:
            f.result()


def chunks(n: int, size: int = CHUNK):
    """``(start, stop)`` row ranges covering ``n`` rows."""
    for a in range(0, n, size):
        yield a, min(n, a + size)


def rows_of(value, a: int, b: int, dtype=np.float64):
    """Slice a per-hair parameter (scalar stays scalar) and shape it to broadcast over (n, C).

    Pass ``dtype=np.float32`` when it multiplies float32 fur: a float64 array, even a 0-d
    one, would lift the whole expression to float64.
    """
    v = np.asarray(value, dtype)
    return v[a:b, None] if v.ndim == 1 else v


def output_points(fur, ctx) -> np.ndarray:
    """Where an operator writes its points: the fur's own array when ``ctx.in_place``."""
    return fur.points if getattr(ctx, "in_place", False) else np.empty(fur.points.shape, np.float32)
