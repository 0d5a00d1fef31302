"""Seams in the weights: the metric on hand-computed cases, and the weights on samples with islands
and ears (the Blender-made monkey head, the creature head, the hand): continuous across every skin
edge, at most 1% of close root pairs apart, and still no cross-talk."""

from __future__ import annotations

import numpy as np
import pytest

from fertility_usd.core.crosstalk import cross_talk
from fertility_usd.core.seams import seam_share, weight_distance
from fertility_usd.core.skin import triangulate
from fertility_usd.core.weights import interpolation_weights


def test_weight_distance_hand_computed():
    gi_a = np.array([[0, 1, 1], [0, 1, 2], [5, 5, 5], [0, 1, 2]])
    gw_a = np.array([[0.5, 0.5, 0.0], [0.6, 0.3, 0.1], [1.0, 0.0, 0.0], [0.5, 0.3, 0.2]])
    gi_b = np.array([[0, 2, 2], [2, 0, 1], [5, 7, 7], [0, 1, 3]])
    gw_b = np.array([[0.5, 0.5, 0.0], [0.1, 0.6, 0.3], [0.75, 0.25, 0.0], [0.5, 0.3, 0.2]])
    # guide 1 only in a (0.5) + guide 2 only in b (0.5); same weights in another slot order;
    # a guide repeated with weight 0 counts once; guide 2 (0.2) against guide 3 (0.2)
    assert np.allclose(weight_distance(gi_a, gw_a, gi_b, gw_b), [1.0, 0.0, 0.5, 0.4])


def _grid(n=40):
    s = np.linspace(0.0, 1.0, n + 1)
    x, y = np.meshgrid(s, s, indexing="ij")
    pts = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1)
    return triangulate(pts, np.full(n * n, 4), quads)


def test_seam_share_sees_a_step_and_not_a_ramp():
    skin = _grid()
    rng = np.random.default_rng(1)
    q = 20000
    tri = rng.integers(0, skin.n_triangles, q)
    b = rng.dirichlet(np.ones(3), q)
    x = skin.evaluate(tri, b)[:, 0]
    gi = np.tile([0, 1, 1], (q, 1))
    ramp = np.stack([1 - x, x, 0 * x], 1)
    step = np.where((x < 0.5)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    # spacing sqrt(1 / 4) = 0.5: pairs within 0.015
    r_ramp = seam_share(skin, tri, b, gi, ramp, guides=4)
    r_step = seam_share(skin, tri, b, gi, step, guides=4)
    assert r_ramp.pairs == r_step.pairs > 100 and np.isclose(r_ramp.radius, 0.015)
    assert r_ramp.seams == 0
    pa, pb = skin.evaluate(tri[r_step.seam_pairs[:, 0]], b[r_step.seam_pairs[:, 0]]), \
        skin.evaluate(tri[r_step.seam_pairs[:, 1]], b[r_step.seam_pairs[:, 1]])
    assert r_step.seams > 0 and ((pa[:, 0] < 0.5) != (pb[:, 0] < 0.5)).all()   # exactly the pairs across x = 0.5
    # bald rows are left out
    gi_bald = gi.copy()
    gi_bald[x < 0.5] = -1
    assert seam_share(skin, tri, b, gi_bald, step, guides=4).seams == 0


def _bound(path):
    from fertility_usd.preview import groom_in_memory
    from fertility_usd.usd import stage as stage_mod

    return groom_in_memory(stage_mod.open_stage(str(path))[0], density=2000.0)


def _shared_edges(skin, count, seed=0):
    """``count`` skin edges shared by two triangles: ``(t1, t2, bary1, bary2)`` of one point on each."""
    t = skin.triangles
    lo = np.minimum(t, np.roll(t, -1, axis=1)).ravel()
    hi = np.maximum(t, np.roll(t, -1, axis=1)).ravel()
    key = lo * skin.n_points + hi
    order = np.argsort(key, kind="stable")
    same = np.flatnonzero(key[order][1:] == key[order][:-1])
    pick = np.random.default_rng(seed).choice(same, min(count, same.size), replace=False)
    h1, h2 = order[pick], order[pick + 1]
    s = np.random.default_rng(seed + 1).uniform(0.05, 0.95, pick.size)

    def bary(h, a_first):
        tri, k = h // 3, h % 3
        out = np.zeros((h.size, 3))
        a_at = np.where(t[tri, k] == lo[h], k, (k + 1) % 3)   # slot of the edge's low point
        b_at = np.where(a_at == k, (k + 1) % 3, k)
        out[np.arange(h.size), a_at] = 1 - s
        out[np.arange(h.size), b_at] = s
        return tri, out

    (t1, b1), (t2, b2) = bary(h1, True), bary(h2, True)
    return t1, t2, b1, b2


@pytest.mark.parametrize("sample", ["suzanne.usdc", "creature_head.usda", "hand.usda"])
def test_weights_continuous_across_skin_edges(samples_dir, sample):
    binding, _ = _bound(samples_dir / sample)[0]
    skin, style = binding.skin, binding.style
    t1, t2, b1, b2 = _shared_edges(skin, 3000)
    assert np.allclose(skin.evaluate(t1, b1), skin.evaluate(t2, b2))
    gi1, gw1 = interpolation_weights(style, skin, t1, b1)
    gi2, gw2 = interpolation_weights(style, skin, t2, b2)
    d = weight_distance(gi1, gw1, gi2, gw2)
    assert (d < 1e-9).all(), np.sort(d)[-5:]   # before the corner blend: 0.5% of edges on the monkey jumped


@pytest.mark.parametrize("sample", ["suzanne.usdc", "creature_head.usda", "hand.usda", "creature_groomed.usda"])
def test_seams_and_cross_talk_on_samples(samples_dir, sample):
    for binding, fur in _bound(samples_dir / sample):
        skin, style = binding.skin, binding.style
        s = seam_share(skin, fur.root_tri, fur.root_bary, fur.guide_indices, fur.guide_weights,
                       guides=int(style.used.sum()), csr=style.skin_graph)
        assert s.pairs >= 50
        assert s.share <= 0.01 + 2.0 / s.pairs, (binding.request.name, s.as_dict())   # 1%, and one or two pairs
        ct = cross_talk(skin, style, fur.root_tri, fur.root_bary, fur.guide_indices, fur.guide_weights,
                        csr=style.skin_graph, max_samples=1000)
        assert ct.offenders == 0


def test_suzanne_is_what_the_docs_say(samples_dir):
    binding, fur = _bound(samples_dir / "suzanne.usdc")[0]
    assert binding.style.n_components == 3            # the head (ears on its sheet) and two eyes
    assert int(binding.style.used.sum()) == 150
    assert binding.skin.tri_face_vertex.size          # faceVarying data as Blender writes them


def test_inspect_reports_seams(samples_dir):
    from fertility_usd.inspection import inspect_path, text_lines

    r = inspect_path(samples_dir / "suzanne.usdc", hairs=4000, crosstalk_samples=200)
    se = r["grooms"][0]["style_mesh"]["seams"]
    assert set(se) == {"share", "seams", "pairs", "radius", "threshold"} and se["pairs"] > 0
    assert any(line.strip().startswith("seams:") for line in text_lines(r))
