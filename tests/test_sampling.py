"""core.sampling: counts, maps, determinism, id stability."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from fertility_usd.core.sampling import (INT32_MAX, hash_u64, hash_uniform, key_of, sample_roots,
                                         triangle_counts)
from fertility_usd.core.skin import triangulate
from fertility_usd.errors import InputError, UsageError


def grid(n=20, size=1.0, z=0.0):
    x, y = np.meshgrid(np.linspace(0, size, n + 1), np.linspace(0, size, n + 1))
    pts = np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]
    i = np.arange(n * n)
    v = (i // n) * (n + 1) + i % n
    quads = np.stack([v, v + 1, v + n + 2, v + n + 1], 1)
    return triangulate(pts, np.full(n * n, 4), quads.ravel())


def icosphere(subdiv=2):
    t = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t],
                  [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(subdiv):
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(e, axis=0, return_inverse=True)
        mid = v[uniq].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = inv.reshape(3, -1).T + len(v)
        v = np.vstack([v, mid])
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        ab, bc, ca = m[:, 0], m[:, 1], m[:, 2]
        f = np.concatenate([np.c_[a, ab, ca], np.c_[b, bc, ab], np.c_[c, ca, bc], np.c_[ab, bc, ca]])
    return triangulate(v, np.full(len(f), 3), f.ravel())


GRID = grid()
SPHERE = icosphere(3)


def test_single_triangle_by_hand():
    sk = triangulate([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [3], [0, 1, 2])
    r = sample_roots(sk, 4.0, seed=7)          # area 0.5 -> exactly 2 hairs (floor(2 + u))
    assert r.ids.tolist() == [0, 1]
    assert r.tri.tolist() == [0, 0]
    np.testing.assert_allclose(r.bary.sum(axis=1), 1.0)
    assert (r.bary >= 0).all()
    # sample 1 is sample 0 advanced by the R2 steps (mod 1), then mapped
    g = 1.32471795724474602596
    r1 = (1 - r.bary[0, 0]) ** 2
    r2 = r.bary[0, 2] / (1 - r.bary[0, 0])
    r1b, r2b = (r1 + 1 / g) % 1, (r2 + 1 / g ** 2) % 1
    s = np.sqrt(r1b)
    np.testing.assert_allclose(r.bary[1], [1 - s, s * (1 - r2b), s * r2b], atol=1e-9)


@pytest.mark.parametrize("skin", [GRID, SPHERE], ids=["grid", "sphere"])
@pytest.mark.parametrize("density", [500.0, 3000.0, 20000.0])
def test_count_matches_density_times_area(skin, density):
    r = sample_roots(skin, density, seed=1)
    expected = density * skin.triangle_areas().sum()
    assert abs(r.count - expected) <= 0.02 * expected


def test_roots_are_valid_and_sorted_by_id():
    r = sample_roots(SPHERE, 5000.0, seed=3)
    T = SPHERE.n_triangles
    assert np.all(np.diff(r.ids) > 0)
    assert r.ids.dtype == np.int64 and r.tri.dtype == np.int64
    np.testing.assert_array_equal(r.ids % T, r.tri)
    np.testing.assert_allclose(r.bary.sum(axis=1), 1.0, atol=1e-12)
    assert (r.bary >= -1e-15).all()


def test_area_uniform_inside_triangles():
    sk = triangulate([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [3], [0, 1, 2])
    r = sample_roots(sk, 40000.0, seed=2)
    np.testing.assert_allclose(r.bary.mean(axis=0), [1 / 3] * 3, atol=0.01)
    # share in the corner region b0 > 0.5 (a quarter of the area)
    assert abs((r.bary[:, 0] > 0.5).mean() - 0.25) < 0.01


def test_same_seed_identical_other_seed_differs():
    a = sample_roots(SPHERE, 2000.0, seed=11)
    b = sample_roots(SPHERE, 2000.0, seed=11)
    c = sample_roots(SPHERE, 2000.0, seed=12)
    for x, y in [(a.ids, b.ids), (a.tri, b.tri), (a.bary, b.bary)]:
        np.testing.assert_array_equal(x, y)
    assert a.ids.shape != c.ids.shape or not np.array_equal(a.bary, c.bary)


def test_zero_map_leaves_faces_bald_per_point_and_per_corner():
    sk = GRID
    pts = sk.points
    m = (pts[:, 0] <= 0.5).astype(float)                    # zero on the right half
    r = sample_roots(sk, 5000.0, seed=1, density_map=m)
    bald = (m[sk.triangles] == 0).all(axis=1)
    assert not np.isin(r.tri, np.flatnonzero(bald)).any()
    fv = np.ones((sk.n_triangles, 3))
    chosen = np.arange(0, sk.n_triangles, 3)
    fv[chosen] = 0.0
    r2 = sample_roots(sk, 5000.0, seed=1, density_map=fv)
    assert not np.isin(r2.tri, chosen).any()
    assert r2.count > 0


def test_map_scales_count():
    m = np.full(GRID.n_points, 0.5)
    r = sample_roots(GRID, 8000.0, seed=5, density_map=m)
    assert abs(r.count - 4000) <= 0.02 * 4000


def test_editing_one_triangle_does_not_touch_others():
    fv = np.ones((GRID.n_triangles, 3))
    a = sample_roots(GRID, 3000.0, seed=4, density_map=fv)
    fv[10] = 3.0
    b = sample_roots(GRID, 3000.0, seed=4, density_map=fv)
    ka, kb = a.tri != 10, b.tri != 10
    np.testing.assert_array_equal(a.ids[ka], b.ids[kb])
    np.testing.assert_array_equal(a.bary[ka], b.bary[kb])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**63 - 1), density=st.floats(10.0, 20000.0),
       factor=st.floats(1.0, 4.0))
def test_more_density_keeps_every_hair(seed, density, factor):
    a = sample_roots(SPHERE, density, seed)
    b = sample_roots(SPHERE, density * factor, seed)
    pos = np.searchsorted(b.ids, a.ids)
    assert (pos < b.count).all()
    np.testing.assert_array_equal(b.ids[pos], a.ids)
    np.testing.assert_array_equal(b.tri[pos], a.tri)
    pa = SPHERE.evaluate(a.tri, a.bary)
    pb = SPHERE.evaluate(b.tri[pos], b.bary[pos])
    assert np.abs(pa - pb).max() <= 1e-6


def test_doubling_density_keeps_roots():
    a = sample_roots(GRID, 2000.0, seed=9)
    b = sample_roots(GRID, 4000.0, seed=9)
    assert set(a.ids.tolist()) <= set(b.ids.tolist())
    idx = np.searchsorted(b.ids, a.ids)
    np.testing.assert_allclose(GRID.evaluate(b.tri[idx], b.bary[idx]), GRID.evaluate(a.tri, a.bary),
                               atol=1e-6)
    assert abs(b.count - 2 * a.count) <= 0.02 * b.count


def test_counts_monotone_in_density():
    c1 = triangle_counts(SPHERE, 1000.0, 3)
    c2 = triangle_counts(SPHERE, 1001.0, 3)
    assert (c2 >= c1).all()


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_density_is_a_usage_error(bad):
    with pytest.raises(UsageError, match="> 0"):
        sample_roots(GRID, bad, 0)


def test_bad_map_is_an_input_error():
    with pytest.raises(InputError, match="shape"):
        sample_roots(GRID, 10.0, 0, density_map=np.ones(7))
    m = np.ones(GRID.n_points)
    m[3] = -1
    with pytest.raises(InputError, match=">= 0"):
        sample_roots(GRID, 10.0, 0, density_map=m)


def test_id_overflow_is_reported_before_allocating():
    sk = triangulate([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], [3, 3], [0, 1, 2, 1, 3, 2])
    with pytest.raises(InputError, match="int32"):
        sample_roots(sk, 1e10, 0)
    r = sample_roots(sk, 2.0 * 1000, 0)
    assert r.ids.max() <= INT32_MAX


def test_empty_map_gives_no_roots():
    r = sample_roots(GRID, 100.0, 0, density_map=np.zeros(GRID.n_points))
    assert r.count == 0 and r.bary.shape == (0, 3)


def test_hash_is_stable_and_uniform():
    k = key_of("x", 1)
    assert k == key_of("x", 1) and k != key_of("x", 2) and k != key_of("y", 1)
    u = hash_uniform(k, np.arange(200000))
    assert 0.0 <= u.min() and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.005
    np.testing.assert_array_equal(hash_uniform(k, np.arange(10, 20)), u[10:20])


def test_hash_streams_at_once_equal_one_stream_at_a_time():
    ids = np.arange(0, 50_008, 7, dtype=np.int64).reshape(2, -1)
    together = hash_u64(99, ids, (0, 5, 2**40))
    assert together.shape == (3,) + ids.shape
    for row, stream in zip(together, (0, 5, 2**40)):
        np.testing.assert_array_equal(row, hash_u64(99, ids, stream))


@settings(max_examples=30, deadline=None)
@given(per_triangle=st.floats(0.02, 0.98), seed=st.integers(0, 2**40))
def test_totals_on_even_triangles_land_within_a_few_hairs(per_triangle, seed):
    # every triangle of GRID has the same area: the golden-ratio offsets make the roundings cancel
    # (independent offsets would spread the total by sqrt(T p (1 - p)), up to ~14 hairs here)
    T = GRID.n_triangles
    density = per_triangle * T / GRID.triangle_areas().sum()
    assert abs(triangle_counts(GRID, density, seed).sum() - per_triangle * T) <= 4.0


def test_totals_spread_less_than_independent_rounding():
    # uneven triangles (an icosphere's vary by ~1.5x): the spread over seeds stays well below what
    # independent per-triangle offsets give, sqrt(sum p (1 - p))
    area = SPHERE.triangle_areas()
    density = 0.3 * SPHERE.n_triangles / area.sum()
    p = density * area - np.floor(density * area)
    independent = np.sqrt((p * (1 - p)).sum())
    totals = np.array([triangle_counts(SPHERE, density, seed).sum() for seed in range(200)])
    assert abs(totals.mean() - density * area.sum()) < 0.5 * independent
    assert totals.std() < 0.6 * independent, (totals.std(), independent)


# ------------------------------------------------------------------------------ painted scatter

def _reference_choice(tri, j, m, K, n):
    """The candidates a painted scatter takes, triangle by triangle in plain Python: the n_t of
    smallest (j + 1/2) / m among those with m > 0, ties by j."""
    take = np.zeros(tri.shape[0], bool)
    start = np.cumsum(K) - K
    for t in range(K.shape[0]):
        rows = [start[t] + k for k in range(int(K[t])) if m[start[t] + k] > 0]
        rows.sort(key=lambda r: ((j[r] + 0.5) / m[r], j[r]))
        take[rows[: int(n[t])]] = True
    return take


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 5), min_size=1, max_size=30), st.integers(0, 2**32 - 1))
def test_painted_choice_equals_a_per_triangle_sort(K_list, seed):
    """Only triangles that keep some but not all of their positive candidates are sorted; the
    choice is the per-triangle sort's all the same (values far apart, so quantised keys agree)."""
    from fertility_usd.core.sampling import _choose_candidates

    rng = np.random.default_rng(seed)
    K = np.asarray(K_list, np.int64)
    tri = np.repeat(np.arange(K.size), K)
    j = np.arange(tri.size) - np.repeat(np.cumsum(K) - K, K)
    m = rng.choice([0.0, 0.125, 0.25, 0.5, 1.0], size=tri.size)
    positive = m > 0
    n_pos = np.bincount(tri, weights=positive, minlength=K.size).astype(np.int64)
    n = np.floor(rng.random(K.size) * (n_pos + 1)).astype(np.int64)
    got = _choose_candidates(tri, j, m, positive, K, n, 1.0, int(K.max()) if K.size else 0)
    assert np.array_equal(got, _reference_choice(tri, j, m, K, n))


@pytest.mark.parametrize("seed", [0, 7])
def test_painted_roots_in_triangle_order_are_the_same_roots(seed):
    from fertility_usd.core.sampling import sample_roots_field

    skin = grid(12)

    def field(t, bary):
        p = skin.evaluate(t, bary)
        return np.where(p[:, 0] > 0.7, 0.0, 0.3 + 0.7 * np.abs(np.sin(9 * p[:, 1])))

    by_id = sample_roots_field(skin, 800.0, seed, field, 1.0)
    by_tri = sample_roots_field(skin, 800.0, seed, field, 1.0, order="triangle")
    assert np.array_equal(by_id.ids, np.sort(by_id.ids))
    o = np.lexsort((by_id.ids, by_id.tri))
    assert np.array_equal(by_tri.ids, by_id.ids[o]) and np.array_equal(by_tri.tri, by_id.tri[o])
    assert np.array_equal(by_tri.bary, by_id.bary[o])
    with pytest.raises(ValueError, match="order"):
        sample_roots_field(skin, 800.0, seed, field, 1.0, order="random")
