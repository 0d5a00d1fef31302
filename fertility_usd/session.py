"""Interactive grooming: bind once, then follow edits of the stage by recomputing what they touch.

    from fertility_usd.session import GroomSession
    session = GroomSession("asset.usda", density=2000, seed=7)   # binds and grows once
    ... edit guides or GOP parameters on session.stage ...
    report = session.update()      # what changed, hairs recomputed, seconds per step
    session.write("fur.usdc")      # the layers groom() writes

The session listens to the stage's change notices (``Usd.Notice.ObjectsChanged``), so an update
re-reads only the prims an edit touched, and compares what it read with what it holds:

- **guide shapes** (points move, roots stay): the guide shapes are made again (cheap), and only
  the hairs that name a changed guide are grown again, plus the members of every clump whose
  centre hair is among them (Clump pulls a hair towards its centre hair);
- **a guide root moved, a guide added or deleted**: the style mesh is built again from the
  previous one (``build_style_mesh(previous=...)``: only new roots are snapped, the colouring
  is made again only in the cells the edit reaches, the border straightening only within its
  reach of what the colouring changed, the style triangles, edges and spacing only around the
  vertices whose cell changed: exactly, or else whole; root insertion and the refined graph
  are whole-array passes), the weights again only for the roots whose search inputs changed
  (``core.weights.update_weight_rows``, written in place), Clump's colouring of the refined
  skin (which has a vertex at every root) is carried over the same way and its membership
  kept when no skin point changed clump; then only the hairs whose weights, guides, clump or
  default width differ are grown again. The skin is not read again, the roots not scattered;
- **a GOP parameter**: the chain reruns from the operator after MeshStyle on (the points after
  MeshStyle are kept), reusing Clump memberships whose density did not change; a change in
  MeshStyle itself reruns the whole chain;
- **a painted map's file saved again** (:meth:`GroomSession.textures_changed`, which ``watch``
  calls for the texture files it polls beside the layers): a density map rebinds the groom (its
  roots change); a GOP parameter's map reruns the chain as for that parameter, with the maps
  read again and the memberships of the Clump steps reading that file made again;
- **the skin, the groom's own settings, anything else**: a full rebind of that groom.

An operator not known to be *local* (``GopSpec.local``: each hair from that hair alone) and
not Clump makes every edit regrow the whole chain. Whatever the path, the result is what a
fresh :func:`pipeline.groom` of the edited stage computes, bit for bit (tests/test_session.py
checks random edit sequences against fresh grooms): each step either runs the pipeline's own
functions on a subset of hairs whose results are known to equal the whole run's, or runs whole.
"""

from __future__ import annotations

import os
import time as _time
from dataclasses import dataclass, field, replace

import numpy as np

from fertility_usd import pipeline
from fertility_usd.gops import registry
from fertility_usd.core import geodesic
from fertility_usd.core.style_mesh import keep_for_edits, prepare_for_edits
from fertility_usd.core.weights import renumber_guides, update_weight_rows
from fertility_usd.gops.clump import clump_centres, clump_members, pull_to_centres
from fertility_usd.gops.fur import Fur


@dataclass(eq=False)
class _ClumpCache:
    key: str                    # the density it was computed for (with the skin and roots: all it depends on)
    clump_id: np.ndarray        # (H,) clump of each hair, -1: none
    centre_hair: np.ndarray     # (K,) row of each clump's centre hair
    centre_pts: np.ndarray      # (K, C, 3) centre hairs' points before the pull
    member_order: np.ndarray    # (M,) hair rows sorted by clump (hairs with a clump only)
    member_start: np.ndarray    # (K + 1,) CSR starts into member_order
    seeds: np.ndarray = None    # clump centres' skin vertices and points (clump_centres)
    cpos: np.ndarray = None
    tree: tuple = None          # their colouring forest on the refined skin (geodesic.colour_tree)
    graph: object = None        # the graph it was made on
    tie_free: bool = None       # geodesic.has_exact_ties said no (None: not looked at yet)


def _clump_cache(key, clump_id, centre_hair, centre_pts, seeds=None, cpos=None, tree=None, graph=None,
                 tie_free=None) -> _ClumpCache:
    has = np.flatnonzero(clump_id >= 0)
    order = has[np.argsort(clump_id[has], kind="stable")]
    start = np.searchsorted(clump_id[order], np.arange(centre_hair.size + 1))
    return _ClumpCache(key, clump_id, centre_hair, centre_pts, order, start, seeds, cpos, tree, graph, tie_free)


def _membership(fur, ctx, density):
    """Clump membership as the Clump operator computes it (``clump_membership``), keeping the
    colouring forest: ``(clump_id, centre_hair, seeds, cpos, tree)``."""
    seeds, cpos = clump_centres(ctx, density)
    if seeds.size == 0 or fur.count == 0:
        return np.full(fur.count, -1, np.int64), np.zeros(0, np.int64), seeds, cpos, None
    graph = ctx.edge_graph()
    tree = geodesic.colour_tree(graph, seeds)
    label = geodesic.labels_of(tree[0], seeds, graph.shape[0])
    clump_id, centre_hair = clump_members(fur, ctx, seeds, cpos, label)
    return clump_id, centre_hair, seeds, cpos, tree


def _csr_rows(order, start, keys) -> np.ndarray:
    """Rows listed under every one of ``keys`` in a CSR (``order``, ``start``)."""
    keys = np.asarray(keys, np.int64)
    if keys.size == 0:
        return np.zeros(0, np.int64)
    a, b = start[keys], start[keys + 1]
    n = b - a
    idx = np.repeat(a - np.cumsum(n) + n, n) + np.arange(int(n.sum()))
    return order[idx]


@dataclass(eq=False)
class _Groom:
    binding: pipeline.Binding
    setup: object = None            # pipeline.GroomSetup it was bound from (its sampled roots)
    fur: Fur = None
    ctx: object = None
    checkpoint: np.ndarray = None   # (H, C, 3) points after the MeshStyle step
    clumps: dict = field(default_factory=dict)  # step index -> _ClumpCache
    guide_order: np.ndarray = None  # hair rows sorted by guide named (any slot)
    guide_start: np.ndarray = None  # (G + 1,)
    # the Vt array (``usd.write.layer_points_buffer``) whose front ``fur.points`` is: a write
    # makes the layer's curve form inside it and then the front again, instead of a copy of
    # every point (None when the layout is not the one relied on)
    points_buffer: object = None

    @property
    def request(self):
        return self.binding.request


def _mesh_style_step(steps) -> int:
    for i, (name, _) in enumerate(steps):
        if name == "MeshStyle":
            return i
    return -1


def _chain_is_local(steps) -> bool:
    """Every operator runs hair by hair, except Clump, which the session knows how to follow."""
    return all(name == "Clump" or registry.get(name).local for name, _ in steps)


class GroomSession:
    """A groom kept alive: bind once, then :meth:`update` after edits of :attr:`stage`.

    Parameters
    ----------
    input : str | os.PathLike | Usd.Stage
        The asset (opened with every payload loaded) or an open stage.
    skin, guides, density, seed, cvs, time, curve_type, curve_form, islands, method, rest_primvar,
    hairs_per_part :
        as :func:`fertility_usd.pipeline.groom` takes them. A session follows grooms of one part
        only: a groom planned in several parts is a UsageError (at the binding, or at
        :meth:`write` when edits made it grow past ``hairs_per_part``).
    log : callable taking one line, optional (the pipeline's log lines).
    """

    def __init__(self, input, *, skin=None, guides=None, density=None, seed=None, cvs=None, time=None,
                 curve_type=None, curve_form=None, islands=None, method=None, rest_primvar=False, log=None,
                 hairs_per_part=None):
        from fertility_usd.usd import stage as stage_mod
        from fertility_usd.usd.changes import ChangeListener

        pipeline.check_overrides(density=density, cvs=cvs, hairs_per_part=hairs_per_part)
        self._hairs_per_part = hairs_per_part
        self._log = log or (lambda m: None)
        self.stage, self.input_path = stage_mod.open_stage(input)
        if self.input_path is None and not isinstance(input, (str, os.PathLike)):
            self.input_path = self.stage.GetRootLayer().realPath or None
        self._skin, self._guides, self._time, self._rest = skin, guides, time, rest_primvar
        self._overrides = pipeline.groom_overrides(density=density, seed=seed, cvs=cvs, curve_type=curve_type,
                                                   curve_form=curve_form, islands=islands, method=method)
        self._weights_note = ""
        self._listener = ChangeListener(self.stage)
        self._changed = self._listener.changed
        self._changed_textures: set[str] = set()   # real paths of texture files saved again
        t = _time.perf_counter()
        self.requests = pipeline.groom_requests(self.stage, skin, guides, self._overrides)
        shared = {}
        self._grooms = [self._bind(r, shared) for r in self.requests]
        self.first_seconds = _time.perf_counter() - t

    # ------------------------------------------------------------------ notices
    def close(self) -> None:
        """Stop listening to the stage."""
        self._listener.revoke()

    def texture_files(self) -> list[str]:
        """Real paths of every texture file the grooms' painted maps read (UDIM tiles each)."""
        files = set()
        for g in self._grooms:
            maps = g.binding.maps
            if maps is not None:
                for tex in maps.textures.textures():
                    files.update(os.path.realpath(p) for p in tex.files())
        return sorted(files)

    def textures_changed(self, paths) -> None:
        """Tell the session that these texture files were saved again (no stage notice says so);
        the next :meth:`update` follows them."""
        self._changed_textures |= {os.path.realpath(os.fspath(p)) for p in paths}

    # ------------------------------------------------------------------ results
    @property
    def grooms(self) -> list[str]:
        return [g.request.name for g in self._grooms]

    def fur(self, name: str | None = None) -> Fur:
        """The current fur of groom ``name`` (default: the first groom)."""
        return self._groom(name).fur

    def binding(self, name: str | None = None) -> pipeline.Binding:
        return self._groom(name).binding

    def _groom(self, name):
        if name is None:
            return self._grooms[0]
        for g in self._grooms:
            if g.request.name == name:
                return g
        from fertility_usd.errors import UsageError
        raise UsageError(f"no groom {name!r} in this session; grooms: {', '.join(self.grooms)}")

    def layer_contents(self) -> list:
        """``usd.write.GroomLayerContent`` of every groom, as :func:`pipeline.groom` writes them."""
        return [pipeline.layer_content(g.binding, g.fur, log=self._log) for g in self._grooms]

    def write(self, output, *, validate: bool = True, parts_folder=None) -> list:
        """Write the fur layer ``output``, its part layers and its entry layer (atomically), as
        ``groom`` writes them (``usd.write.FurWriter``: the same parts, proxy and bytes)."""
        from fertility_usd.usd import write

        write.check_output_path(output, self.input_path, stage=self.stage)
        plans = [self._one_part(g) for g in self._grooms]
        skins = {}
        for g in self._grooms:
            skins[g.request.skin] = skins.get(g.request.skin, 0) + 1
        writer = pipeline.fur_writer(output, self.input_path, self.stage, self.requests, self._overrides,
                                     skin=self._skin, guides=self._guides, time=self._time, validate=validate,
                                     hairs_per_part=self._hairs_per_part, parts_folder=parts_folder)
        try:
            for g, (total, n) in zip(self._grooms, plans):
                # the writer makes the curve form inside the buffer only when the points are its front
                pipeline.write_grown(writer, g.binding, g.fur, total=total, hairs_per_part=n,
                                     cells_shared=skins[g.request.skin] > 1, log=self._log,
                                     points_buffer=g.points_buffer)
            return writer.finish()
        except BaseException:
            writer.abort()
            raise

    def _one_part(self, g: _Groom) -> tuple[int, int]:
        """``(hairs the groom's plan counts, hairs per part)`` as a fresh ``groom`` plans them;
        UsageError when that plan has several parts (a session follows grooms of one part)."""
        from fertility_usd.core import parts as parts_mod
        from fertility_usd.errors import UsageError

        b, counts = g.binding, g.setup.counts_all
        bald = pipeline.bald_triangles(b.skin, b.style, b.request)
        total = int(counts.sum() if bald is None else counts[~bald].sum())
        hpp = self._hairs_per_part
        n = parts_mod.default_hairs_per_part(b.points_per_curve) if hpp is None else int(hpp)
        if n <= 0:  # as bind_setup: one part
            n = max(total, 1)
        if total > n:
            raise UsageError(f"groom {b.request.name!r}: {total} hairs make {-(-total // n)} parts of at most {n}; "
                             f"an interactive session follows grooms of one part only (lower the density, or "
                             f"run fertility-usd groom)")
        return total, n

    # ------------------------------------------------------------------ binding and growing
    def _bind(self, req, shared=None) -> _Groom:
        from fertility_usd.errors import UsageError

        setup = pipeline.bind_setup(self.stage, req, time=self._time, log=self._log, rest_primvar=self._rest,
                                    shared=shared, hairs_per_part=self._hairs_per_part)
        if setup.n_parts > 1:
            raise UsageError(f"groom {req.name!r}: {setup.plan.total} hairs make {setup.n_parts} parts of at most "
                             f"{setup.plan.hairs_per_part}; an interactive session follows grooms of one part only "
                             f"(lower the density, or run fertility-usd groom)")
        b = pipeline.bind_part(setup, 0)
        b.bald += setup.bald_planned
        g = _Groom(binding=b, setup=setup)
        self._index_guides(g)
        self._grow_all(g)
        keep_for_edits(b.skin)  # after the chain's temporaries are gone: root edits reuse it
        prepare_for_edits(b.style)
        # whether the colourings may be made again locally (exact ties: never), looked at now
        # rather than at the first root edit
        style = b.style
        if style.colour_state is not None and style.tie_free is None:
            style.tie_free = not geodesic.has_exact_ties(style.skin_graph, *style.colour_state[:2])
        for c in g.clumps.values():
            if c.tree is not None and c.tie_free is None:
                c.tie_free = not geodesic.has_exact_ties(c.graph, *c.tree[:2])
        return g

    def _index_guides(self, g: _Groom) -> None:
        gi = g.binding.guide_indices
        G = g.binding.guide_counts.size
        flat = gi.ravel()
        rows = np.repeat(np.arange(gi.shape[0], dtype=np.int64), gi.shape[1])
        order = np.argsort(flat, kind="stable")
        g.guide_order = rows[order].astype(np.int32 if gi.shape[0] < 2**31 else np.int64)
        g.guide_start = np.searchsorted(flat[order], np.arange(G + 1))

    def _reindex_guides(self, g: _Groom, old_gi, guide_map, rows) -> bool:
        """The guide -> hairs index after a root edit, from the old one: guides renumbered
        (``guide_map`` keeps their order), the hairs at ``rows`` (weighted again; ``old_gi``
        their guides before, old numbers) moved."""
        gm = np.asarray(guide_map, np.int64)
        live = gm[gm >= 0]
        if g.guide_order is None or (live.size > 1 and np.any(np.diff(live) <= 0)):
            return False
        counts = np.diff(g.guide_start)
        G = g.binding.guide_counts.size
        lookup = np.append(np.where(gm < G, gm, -1), -1)
        # guides keep their order, so the hairs sorted by guide stay sorted by the new numbers:
        # take out the entries of the hairs whose guides changed (and of gone guides), put the
        # hairs back under their new guides; no pass over every entry but two copies
        new_gi = g.binding.guide_indices[rows]
        ch_mask = np.any(lookup[old_gi] != new_gi, axis=1)
        ch = rows[ch_mask]
        gone = np.flatnonzero(gm < 0)
        identity = gm.shape[0] == G and gone.size == 0 and np.array_equal(gm, np.arange(G))
        if ch.size == 0 and identity:
            return True
        aff = np.unique(np.concatenate([old_gi[ch_mask].ravel(), gone]))
        a, n = g.guide_start[aff], counts[aff]
        pos = np.repeat(a - np.cumsum(n) + n, n) + np.arange(int(n.sum()))
        in_ch = np.isin(g.guide_order[pos], ch)
        of_gone = np.repeat(gm[aff] < 0, n)
        if np.any(of_gone & ~in_ch):  # a hair of a gone guide not weighted again: start over
            return False
        rem = np.sort(pos[in_ch | of_gone])
        left = counts - np.bincount(np.searchsorted(g.guide_start, rem, side="right") - 1, minlength=counts.size)
        live = np.flatnonzero(gm >= 0)
        mid = np.zeros(G, np.int64)
        mid[gm[live]] = left[live]
        add_g = g.binding.guide_indices[ch].ravel()
        add_r = np.repeat(ch, 3).astype(g.guide_order.dtype)
        # by guide: entries of guides whose segments start at one position (empty ones between)
        # go in in guide order
        by = np.argsort(add_g, kind="stable")
        add_g, add_r = add_g[by], add_r[by]
        at = np.concatenate([[0], np.cumsum(mid)])[add_g]
        g.guide_order = np.insert(np.delete(g.guide_order, rem), at, add_r)
        g.guide_start = np.concatenate([[0], np.cumsum(mid + np.bincount(add_g, minlength=G))])
        return True

    def _grow_all(self, g: _Groom, start: int = 0) -> int:
        """Run the chain for every hair (from the checkpoint after MeshStyle when ``start`` > it)."""
        from fertility_usd.usd import write

        steps = g.request.gops
        m = _mesh_style_step(steps)
        if start > m >= 0 and g.checkpoint is not None and g.fur is not None:
            fur = g.fur
            np.copyto(fur.points, g.checkpoint)
            # MeshStyle leaves every hair its root width at every point: the default width
            fur.widths[...] = np.float32(pipeline.default_width(g.binding.style))
            fur = replace(fur, extra={})
            first = m + 1
        else:
            b = g.binding
            # owned: the fur's points keep it alive wherever they go (session.fur() hands them out)
            made = write.layer_points_buffer(b.roots.count, b.points_per_curve, b.request.curve_type,
                                             b.request.curve_form, owned=True)
            fur, g.ctx = pipeline.grow_start(b, points_out=None if made is None else made[1])
            g.points_buffer = None if made is None else made[0]
            del made
            first = 0
        fur = self._run_steps(g, fur, steps, first, rows=None)
        g.fur = pipeline.finish_widths(fur)
        if g.points_buffer is not None and not write.is_front_of(g.points_buffer, g.fur.points):
            g.points_buffer = None  # an operator made a new array: the buffer would only hold memory
        if g.binding.maps is not None:
            g.binding.maps.forget_roots()
        return g.fur.count

    def _run_steps(self, g: _Groom, fur: Fur, steps, first: int, rows):
        """Steps ``first:`` of the chain on ``fur`` (all hairs, or the hairs at ``rows``).

        Runs of operators between Clump steps go through ``registry.run_chain`` as the pipeline's
        do (a split at an operator that is no per-hair pass changes nothing: the chain flushes
        its group of passes there anyway).
        """
        ctx = g.ctx
        m = _mesh_style_step(steps)
        i = first
        while i < len(steps):
            name, params = steps[i]
            if name == "Clump":
                fur = self._clump_step(g, fur, i, params, rows)
                i += 1
                continue
            j = i
            while j < len(steps) and steps[j][0] != "Clump" and not (j > i and j == m + 1):
                j += 1
            fur = registry.run_chain(fur, ctx, steps[i:j])
            if i <= m < j:  # the checkpoint: points after MeshStyle
                if rows is None:
                    g.checkpoint = fur.points.copy()
                elif g.checkpoint is not None:
                    g.checkpoint[rows] = fur.points
            i = j
        return fur

    def _clump_step(self, g: _Groom, fur: Fur, i: int, params, rows):
        spec = registry.get("Clump")
        kw = registry.resolve_params(spec, fur, g.ctx, params)
        density = kw.pop("density")
        if rows is None:
            key = repr(density)
            cache = g.clumps.get(i)
            if cache is None or cache.key != key:
                clump_id, centre_hair, seeds, cpos, tree = _membership(fur, g.ctx, density)
                graph, tie_free = g.ctx.edge_graph(), None
            else:
                clump_id, centre_hair = cache.clump_id, cache.centre_hair
                seeds, cpos, tree, graph, tie_free = cache.seeds, cache.cpos, cache.tree, cache.graph, cache.tie_free
            centre_pts = fur.points[centre_hair].copy()
            g.clumps[i] = _clump_cache(key, clump_id, centre_hair, centre_pts, seeds, cpos, tree, graph, tie_free)
            return pull_to_centres(fur, g.ctx, clump_id, centre_pts, **kw)
        cache = g.clumps[i]
        pos = np.searchsorted(rows, cache.centre_hair)
        pos_ok = np.minimum(pos, rows.size - 1)
        here = rows[pos_ok] == cache.centre_hair
        cache.centre_pts[here] = fur.points[pos_ok[here]]
        return pull_to_centres(fur, g.ctx, cache.clump_id[rows], cache.centre_pts, **kw)

    def _grow_rows(self, g: _Groom, rows: np.ndarray) -> int:
        """Grow the hairs at ``rows`` (sorted, closed under clumps) again and put them in place."""
        if rows.size == 0:
            return 0
        b = g.binding
        full = g.fur
        width = pipeline.default_width(b.style)
        C = b.points_per_curve
        sub = Fur(ids=full.ids[rows], root_tri=full.root_tri[rows], root_bary=full.root_bary[rows],
                  root_position=full.root_position[rows], root_normal=full.root_normal[rows],
                  points=np.empty((rows.size, C, 3), np.float32), widths=np.full((rows.size, 1), width, np.float32),
                  guide_indices=full.guide_indices[rows], guide_weights=full.guide_weights[rows])
        sub = pipeline.finish_widths(self._run_steps(g, sub, g.request.gops, 0, rows=rows))
        if b.maps is not None:
            b.maps.forget_roots()
        full.points[rows] = sub.points
        full.widths[rows] = sub.widths
        return int(rows.size)

    def _clump_closure(self, g: _Groom, mask: np.ndarray) -> np.ndarray:
        """``mask`` (H,) bool of hairs whose inputs changed -> sorted rows to grow again: with
        them, every member of a clump whose centre hair is among them, step after step."""
        for i in sorted(g.clumps):
            c = g.clumps[i]
            hit = np.flatnonzero(mask[c.centre_hair])
            if hit.size:
                mask[_csr_rows(c.member_order, c.member_start, hit)] = True
        return np.flatnonzero(mask)

    # ------------------------------------------------------------------ updates
    def update(self) -> dict:
        """Follow the edits made on :attr:`stage` since the last update (or the binding).

        Returns
        -------
        dict: ``changes`` (one line per groom and edit), ``hairs`` (recomputed, all grooms),
        ``seconds`` (per step: ``read``, ``style_mesh``, ``weights``, ``grow``, ``total``) and
        ``grooms`` (the same per groom).

        Raises
        ------
        FertilityError
            The edited stage is not a valid groom; the session keeps its last good fur and the
            pending changes (the next update looks at them again).
        """
        clock = _time.perf_counter
        t0 = clock()
        changed = set(self._changed)
        textures = set(self._changed_textures)
        seconds = {"read": 0.0, "style_mesh": 0.0, "weights": 0.0, "grow": 0.0}
        out = {"changes": [], "hairs": 0, "seconds": seconds, "grooms": []}
        if not changed and not textures:
            seconds["total"] = clock() - t0
            return out
        guide_prims = {p for g in self._grooms for p in g.request.guides}
        skin_prims = {g.request.skin for g in self._grooms}
        # a change on guide prims only (the interactive case) cannot change which grooms exist
        only_guides = all(any(_related(c, p) for p in guide_prims) and not any(_related(c, s) for s in skin_prims)
                          and c != "/" for c in changed)
        t = clock()
        requests = self.requests if only_guides else pipeline.groom_requests(self.stage, self._skin, self._guides,
                                                                             self._overrides)
        seconds["read"] += clock() - t
        plans = []
        same_grooms = [r.name for r in requests] == [g.request.name for g in self._grooms]
        for k, req in enumerate(requests):
            old = self._grooms[k] if same_grooms else None
            plans.append(self._plan(old, req, changed, seconds, textures))
        # nothing above changed the session: commit
        new_grooms = []
        for plan in plans:
            g, lines, hairs = plan()
            new_grooms.append(g)
            out["changes"].extend(f"{g.request.name}: {line}" for line in lines)
            out["hairs"] += hairs
            out["grooms"].append({"name": g.request.name, "changes": lines, "hairs": hairs})
        self._grooms = new_grooms
        self.requests = requests
        self._changed -= changed
        self._changed_textures -= textures
        seconds["total"] = clock() - t0
        return out

    def _plan(self, g: _Groom | None, req, changed, seconds, textures=frozenset()):
        """Read what an edit touched and decide the work; returns a function doing it. Every
        input error is raised here, before the session changes (a rebind runs here whole)."""
        clock = _time.perf_counter
        repainted = _repainted_specs(g, textures) if g is not None else set()
        if (g is None or not _params_equal(dict(_request_key(g.request)), dict(_request_key(req)))
                or any(_related(c, req.skin) for c in changed) or req.density_map in repainted):
            t = clock()
            ng = self._bind(req)
            seconds["grow"] += clock() - t
            why = ("groom added" if g is None else "density map saved again: full rebind" if req.density_map in repainted
                   else "full rebind (skin or groom settings changed)")
            return lambda: (ng, [why], ng.fur.count)
        b = g.binding
        gsrc = b.guide_src
        if any(_related(c, p) for c in changed for p in req.guides):
            from fertility_usd.usd import read

            t = clock()
            gsrc = read.read_guides(self.stage, req.guides, self._time, bind_pose=self._rest)  # as bind_setup reads
            seconds["read"] += clock() - t
        old = b.guide_src
        same_points = gsrc is old or (np.array_equal(gsrc.counts, old.counts)
                                      and np.array_equal(gsrc.points, old.points, equal_nan=True))
        same_meta = gsrc is old or (gsrc.types == old.types and gsrc.bases == old.bases and gsrc.wraps == old.wraps
                                    and gsrc.prim_paths == old.prim_paths)
        if not same_meta:  # curve type or basis: how guides are read may change with them
            return self._plan(None, req, changed, seconds)
        first_step = _first_difference(g.request.gops, req.gops)
        repainted_steps = [i for i, (_, params) in enumerate(req.gops)
                           if any(isinstance(ref := registry._primvar_ref(v), registry.MapRef) and ref.spec in repainted
                                  for v in params.values())]
        fresh_maps = None
        if repainted_steps:
            # the maps read again from their files (a new cache: the old texels are stale)
            t = clock()
            fresh_maps = pipeline.open_skin_maps(req, b.skin, b.src)
            seconds["read"] += clock() - t
            first_step = min(repainted_steps[0], len(req.gops) if first_step is None else first_step)
        if same_points and first_step is None:
            return lambda: (g, [], 0)
        same_roots = same_points or (np.array_equal(gsrc.counts, old.counts)
                                     and np.array_equal(_roots(gsrc), _roots(old), equal_nan=True))
        new_b = replace(b, guide_src=gsrc, request=req)
        if fresh_maps is not None:
            new_b = replace(new_b, maps=fresh_maps)
        if not same_roots:
            from fertility_usd.core import curves as curves_mod

            t = clock()
            guide_curves = curves_mod.CurveSet(gsrc.points, gsrc.counts)
            guide_map = _guide_map(_roots(old), _roots(gsrc))
            bases, basis_of_curve = gsrc.curve_bases()
            style, usable, reasons, _ = pipeline.build_groom_style(
                b.skin, guide_curves, req.method, bases, basis_of_curve, log=self._log, previous=b.style,
                guide_map=guide_map, topology=False)
            dropped = pipeline.dropped_guides(req, gsrc, style, reasons)
            prepare_for_edits(style)  # built whole: the next edit may be local again
            seconds["style_mesh"] += clock() - t
            t = clock()
            got = None
            if b.bald == 0:  # every sampled root has guides: the same roots keep them or not
                got = update_weight_rows(b.style, style, b.skin, guide_map, b.roots.tri, b.roots.bary,
                                         islands=req.islands)
            if got is not None and not (got[1][:, 0] >= 0).all():
                got = None
            if got is not None and got[3] is not None:  # renumbered: no kept hair may lose its guide
                lost = got[3][b.guide_indices[:, 0]] < 0
                lost[got[0]] = False
                if lost.any():
                    got = None
            patch = None
            if got is not None:
                # the same arrays, written in place when the edit is applied (no copies of them)
                roots_s, gi, gw, root_points, bald = b.roots, b.guide_indices, b.guide_weights, b.root_points, 0
                self._weights_note = f"weights again for {got[0].size} roots"
                weight_rows, patch = got[0], got
            else:
                roots_s, gi, gw, root_points, bald = pipeline.bind_weights(style, b.skin, pipeline.sampled_roots(g.setup),
                                                                           req.islands)
                self._weights_note = "weights of every root again"
                weight_rows = None
            seconds["weights"] += clock() - t
            new_b = replace(new_b, style=style, roots=roots_s, guide_indices=gi, guide_weights=gw,
                            root_points=root_points, guide_counts=guide_curves.counts,
                            points_per_curve=pipeline.fur_points_per_curve(req, guide_curves.counts, style),
                            dropped=dropped, bald=bald)

        edit = None if same_roots else (guide_map, weight_rows, patch)

        def apply():
            lines = []
            t = clock()
            if fresh_maps is not None:
                lines.append(f"map(s) saved again: {', '.join(sorted({s.file for s in repainted}))}")
                if g.ctx is not None:
                    g.ctx.maps = fresh_maps
                for i in repainted_steps:   # a Clump reading the file: its membership made again
                    g.clumps.pop(i, None)
            hairs = self._apply(g, new_b, same_points, same_roots, first_step, lines, edit)
            seconds["grow"] += clock() - t
            return g, lines, hairs
        return apply

    def _apply(self, g: _Groom, nb, same_points, same_roots, first_step, lines, edit=None) -> int:
        b = g.binding
        steps = nb.request.gops
        local = _chain_is_local(steps)
        g.binding = nb
        if not same_roots:
            # the setup's style mesh was the bound one: hold the new one there, not two of them
            # (the session reads only the setup's sampled roots and counts)
            g.setup = replace(g.setup, style=nb.style)
            guide_map, weight_rows, patch = edit
            if patch is not None:
                rows_w, gi_r, gw_r, lookup = patch
                old_rows = (nb.guide_indices[rows_w], nb.guide_weights[rows_w])  # copies (fancy indexing)
                renumber_guides(nb.guide_indices, lookup)
                nb.guide_indices[rows_w] = gi_r
                nb.guide_weights[rows_w] = gw_r
            else:
                old_rows = (b.guide_indices, b.guide_weights)   # every row weighted again, new arrays
            if weight_rows is None or not self._reindex_guides(g, old_rows[0], guide_map, weight_rows):
                self._index_guides(g)
            st = nb.style.stats
            local = [k for k in ("colouring", "borders", "cells") if st.get("local_" + k)]
            whole = [k for k in ("colouring", "borders", "cells") if not st.get("local_" + k)]
            how = (f"{', '.join(local)} made again locally" if local else "") + \
                  ("; " if local and whole else "") + (f"{', '.join(whole)} whole" if whole else "")
            lines.append(f"guide roots changed: style mesh built again ({how}), {self._weights_note}")
            same_hairs = (nb.roots.count == b.roots.count and np.array_equal(nb.roots.ids, b.roots.ids)
                          and nb.points_per_curve == b.points_per_curve)
            # the default width reaches the layer only when no Width operator writes the widths
            # (no operator makes points from widths)
            widths_ok = (pipeline.default_width(nb.style) == pipeline.default_width(b.style)
                         or any(name == "Width" for name, _ in steps))
            if not (same_hairs and local and first_step is None and g.fur is not None and widths_ok):
                lines.append("whole chain regrown (hairs, default width or operators changed)")
                g.fur, g.checkpoint, g.clumps = None, None, {}
                return self._grow_all(g)
            return self._regrow_changed(g, b, lines, guide_map, weight_rows, old_rows)
        if not same_points:
            old_shapes = g.ctx.guides
            g.ctx.guides = pipeline.guide_shapes(nb, nb.skin, nb.guide_src.points, old_shapes)
            changed = _changed_guides(old_shapes, g.ctx.guides)
            lines.append(f"{changed.size} guide shape(s) changed")
            if first_step is not None or not local:
                lines.append("operators changed too: whole chain regrown" if first_step is not None
                             else "an operator in the chain is not local: whole chain regrown")
                return self._grow_all(g)
            mask = np.zeros(g.fur.count, bool)
            mask[_csr_rows(g.guide_order, g.guide_start, changed)] = True
            return self._grow_rows(g, self._clump_closure(g, mask))
        lines.append(f"operator {steps[first_step][0]!r} (step {first_step}) changed"
                     if first_step < len(steps) else "operators removed")
        m = _mesh_style_step(steps)
        if first_step > m >= 0 and _mesh_style_step(b.request.gops) == m:
            lines.append(f"chain rerun from step {m + 1} (the points after MeshStyle kept)")
            # memberships of Clump steps stay (same density: same membership), wherever they are
            g.clumps = {i: c for i, c in g.clumps.items() if i < len(steps) and steps[i][0] == "Clump"}
            return self._grow_all(g, start=m + 1)
        lines.append("whole chain rerun")
        return self._grow_all(g)

    def _regrow_changed(self, g: _Groom, old_b, lines, guide_map, weight_rows, old_rows) -> int:
        """After new weights: grow again the hairs whose inputs differ (weights, guide shapes,
        roots, clump or clump centre), and what their clumps need."""
        nb = g.binding
        old_fur, old_ctx, old_clumps = g.fur, g.ctx, g.clumps
        # same roots on the same skin: root positions and normals are the same bits (grow_start
        # evaluates them from the skin, the triangle and the barycentrics alone)
        ctx = pipeline.grow_context(nb, previous_guides=old_ctx.guides)
        G = nb.guide_counts.size
        o = np.full(G, -1, np.int64)
        hit = np.flatnonzero(guide_map >= 0)
        o[guide_map[hit]] = hit
        a, bb = old_ctx.guides, ctx.guides
        has = np.flatnonzero(o >= 0)
        same_shape = np.zeros(G, bool)
        same_shape[has] = (np.all(a.offsets[o[has]].reshape(has.size, -1).view(np.uint64)
                                  == bb.offsets[has].reshape(has.size, -1).view(np.uint64), axis=1)
                           & np.all(a.normals[o[has]].view(np.uint64) == bb.normals[has].view(np.uint64), axis=1))
        need = np.zeros(nb.roots.count, bool)
        # hairs naming a guide whose shape differs (or that is new), found through the guide index
        need[_csr_rows(g.guide_order, g.guide_start, np.flatnonzero(~same_shape))] = True
        rows = np.arange(nb.roots.count) if weight_rows is None else weight_rows
        gi_o, gi_n = old_rows[0], nb.guide_indices[rows]
        need[rows] |= ~(np.all(old_rows[1] == nb.guide_weights[rows], axis=1)
                        & np.all(o[gi_n] == gi_o, axis=1))
        lines.append(f"{int(need.sum())} hairs with new weights or guides")
        fur = replace(old_fur, guide_indices=nb.guide_indices, guide_weights=nb.guide_weights)
        g.fur, g.ctx = fur, ctx
        # memberships again: they follow the geodesics of the refined skin (a vertex at every root)
        clumps = {}
        for i, (name, params) in enumerate(nb.request.gops):
            if name != "Clump":
                continue
            density = registry.resolve_params(registry.get("Clump"), fur, ctx, params)["density"]
            old = old_clumps.get(i)
            if old is not None and old.key != repr(density):
                old = None
            cid, centre, seeds, cpos, tree, how, tie_free = self._membership_after_edit(fur, ctx, density, old,
                                                                                         nb.style)
            lines.append(f"Clump (step {i}) membership: {how}")
            C = nb.points_per_curve
            pts = np.zeros((centre.size, C, 3), np.float32)
            if old is not None and cid is old.clump_id:
                pts = old.centre_pts
            elif old is None:
                need[centre] = True
            else:
                # a hair's centre changed: grown again; a centre without its points kept: grown again
                new_centre = np.where(cid >= 0, centre[np.maximum(cid, 0)], -1)
                old_centre = np.where(old.clump_id >= 0, old.centre_hair[np.maximum(old.clump_id, 0)], -1)
                need |= new_centre != old_centre
                k_old = np.full(fur.count, -1, np.int64)
                k_old[old.centre_hair] = np.arange(old.centre_hair.size)
                was = k_old[centre]
                pts[was >= 0] = old.centre_pts[was[was >= 0]]
                need[centre[was < 0]] = True
            graph = ctx.edge_graph()
            if old is not None and cid is old.clump_id:
                clumps[i] = replace(old, centre_pts=pts, tree=tree, graph=graph, tie_free=tie_free)
            else:
                clumps[i] = _clump_cache(repr(density), cid, centre, pts, seeds, cpos, tree, graph, tie_free)
        g.clumps = clumps
        return self._grow_rows(g, self._clump_closure(g, need))

    @staticmethod
    def _membership_after_edit(fur, ctx, density, old, style):
        """Clump membership on the new refined skin: its colouring made again only where the
        root edit reached (exact, else whole), and the old membership kept when no skin
        point changed clump. Returns ``(clump_id, centre_hair, seeds, cpos, tree, what was done,
        tie_free)``."""
        if old is None or old.tree is None or style.carried is None:
            return (*_membership(fur, ctx, density), "coloured whole", None)
        if old.tie_free is None:  # once per whole colouring (see geodesic.has_exact_ties)
            old.tie_free = not geodesic.has_exact_ties(old.graph, *old.tree[:2])
        if not old.tie_free:
            return (*_membership(fur, ctx, density), "coloured whole (exact ties in it)", None)
        graph = ctx.edge_graph()
        n_new = graph.shape[0]
        vmap, dirty = style.carried
        source, dist, pred, lost = geodesic.carry_forest(vmap, n_new, *old.tree, prefix=ctx.skin.n_points)
        found = geodesic.recolour_local(graph, old.seeds, source, dist, pred, np.union1d(dirty, lost),
                                        overwrite=True)  # carry_forest's own arrays
        how, tie_free = "coloured again locally", True
        if found is None:
            tree, how, tie_free = geodesic.colour_tree(graph, old.seeds), "coloured whole (a tie or a large region)", None
        else:
            tree = found[:3]
        n0 = ctx.skin.n_points
        if old.seeds.size and int(old.seeds.max()) < n0:
            # seeds on skin points (the same ids in both): a label is its seed vertex
            a, b = tree[0][:n0], old.tree[0][:n0]
            same = bool(np.all((a == b) | ((a < 0) & (b < 0))))
        else:
            same = np.array_equal(geodesic.labels_of(tree[0], old.seeds, n_new)[:n0],
                                  geodesic.labels_of(old.tree[0], old.seeds, old.tree[0].shape[0])[:n0])
        if same:  # hairs read the labels of skin points only
            return old.clump_id, old.centre_hair, old.seeds, old.cpos, tree, how + ", unchanged", tie_free
        label = geodesic.labels_of(tree[0], old.seeds, n_new)
        cid, centre = clump_members(fur, ctx, old.seeds, old.cpos, label)
        return cid, centre, old.seeds, old.cpos, tree, how, tie_free


def _related(changed: str, prim: str) -> bool:
    """A change at prim path ``changed`` may touch ``prim`` (itself, an ancestor or a descendant)."""
    if changed == prim or changed == "/":
        return True
    return prim.startswith(changed + "/") or changed.startswith(prim + "/")


def _request_key(r):
    """Everything of a request but its operators (a difference there: the groom is bound again)."""
    from dataclasses import fields

    return [(f.name, getattr(r, f.name)) for f in fields(r) if f.name not in ("gops", "source")]


def _repainted_specs(g: _Groom, textures) -> set:
    """The texture specs of groom ``g``'s maps that read any of the real paths ``textures``."""
    maps = g.binding.maps
    if not textures or maps is None:
        return set()
    return {tex.spec for tex in maps.textures.textures()
            if any(os.path.realpath(p) in textures for p in tex.files())}


def _first_difference(old_steps, new_steps):
    """Index of the first step that differs (name or parameters), None when the chains are equal."""
    for i, (a, b) in enumerate(zip(old_steps, new_steps)):
        if a[0] != b[0] or not _params_equal(a[1], b[1]):
            return i
    if len(old_steps) != len(new_steps):
        return min(len(old_steps), len(new_steps))
    return None


def _params_equal(a: dict, b: dict) -> bool:
    if set(a) != set(b):
        return False
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not np.array_equal(np.asarray(x), np.asarray(y)):
                return False
        else:
            try:
                differ = type(x) is not type(y) or bool(x != y)
            except (ValueError, TypeError):  # a value whose comparison is no plain bool: call it changed
                differ = True
            if differ:
                return False
    return True


def _roots(gsrc) -> np.ndarray:
    """``(G, 3)`` where each guide's curve starts, as the style mesh takes it (a cubic guide's
    start is no control point: moving its second one may move its root)."""
    from fertility_usd.core.curves import CurveSet

    return pipeline.guide_starts(CurveSet(gsrc.points, gsrc.counts), *gsrc.curve_bases())


def _changed_guides(old, new) -> np.ndarray:
    """Guides whose offsets or root normal differ (bitwise)."""
    G = old.offsets.shape[0]
    a = old.offsets.reshape(G, -1)
    b = new.offsets.reshape(G, -1)
    diff = np.any(a.view(np.uint64) != b.view(np.uint64), axis=1)
    diff |= np.any(old.normals.view(np.uint64) != new.normals.view(np.uint64), axis=1)
    return np.flatnonzero(diff)


def _guide_map(old_roots: np.ndarray, new_roots: np.ndarray) -> np.ndarray:
    """``(G_old,)`` each old guide's index among the new ones (-1: gone), matching the longest
    run of equal roots at the start and at the end (one guide moved, added or deleted). Only a
    hint: the style mesh checks every guide it is told is the same."""
    a = np.ascontiguousarray(old_roots).view(np.uint64).reshape(old_roots.shape[0], -1)
    b = np.ascontiguousarray(new_roots).view(np.uint64).reshape(new_roots.shape[0], -1)
    n = min(a.shape[0], b.shape[0])
    diff = np.flatnonzero(np.any(a[:n] != b[:n], axis=1))
    head = int(diff[0]) if diff.size else n
    ra, rb = a[::-1][:n], b[::-1][:n]
    diff = np.flatnonzero(np.any(ra != rb, axis=1))
    tail = min(int(diff[0]) if diff.size else n, n - head)
    out = np.full(a.shape[0], -1, np.int64)
    out[:head] = np.arange(head)
    out[a.shape[0] - tail:] = b.shape[0] - tail + np.arange(tail)
    if a.shape[0] == b.shape[0]:  # same count: the guides between are the same guides, edited
        out[head:a.shape[0] - tail] = np.arange(head, a.shape[0] - tail)
    return out
