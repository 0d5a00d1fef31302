"""core.threads: the worker count, and the cap that work beside a compiled search takes."""

from __future__ import annotations

import threading

import numpy as np

from fertility_usd.core import threads


def test_fewer_workers_caps_this_thread_only(monkeypatch):
    monkeypatch.setenv("FERTILITY_THREADS", "4")
    seen = {}

    def other():
        seen["other"] = threads.worker_count()

    assert threads.worker_count() == 4
    with threads.fewer_workers(1):
        assert threads.worker_count() == 3
        t = threading.Thread(target=other)
        t.start()
        t.join()
        with threads.fewer_workers(5):  # nested, and never below one
            assert threads.worker_count() == 1
        assert threads.worker_count() == 3
    assert threads.worker_count() == 4
    assert seen["other"] == 4


def test_fewer_workers_is_released_on_error(monkeypatch):
    monkeypatch.setenv("FERTILITY_THREADS", "2")
    try:
        with threads.fewer_workers(1):
            assert threads.worker_count() == 1
            raise KeyError("x")
    except KeyError:
        pass
    assert threads.worker_count() == 2


def test_run_blocks_gives_the_same_result_under_the_cap(monkeypatch):
    monkeypatch.setenv("FERTILITY_THREADS", "2")
    a = np.arange(10_000, dtype=np.float64)

    def run():
        out = np.empty_like(a)

        def block(s):
            out[s:s + 1000] = np.sqrt(a[s:s + 1000]) * 3.0
        threads.run_blocks(block, range(0, a.size, 1000))
        return out

    free = run()
    with threads.fewer_workers(1):
        capped = run()
    assert np.array_equal(free, capped)


def test_leaving_a_core_runs_the_function_under_the_cap(monkeypatch):
    monkeypatch.setenv("FERTILITY_THREADS", "3")
    assert threads.leaving_a_core(threads.worker_count) == 2
    assert threads.worker_count() == 3


def test_a_groom_runs_its_beside_work_on_one_core_fewer(monkeypatch, tmp_path, samples_dir):
    from fertility_usd import pipeline

    monkeypatch.setenv("FERTILITY_THREADS", "2")
    seen = []
    beside = pipeline._beside_style

    def watched(*args, **kwargs):
        seen.append(threads.worker_count())
        return beside(*args, **kwargs)

    monkeypatch.setattr(pipeline, "_beside_style", watched)
    pipeline.groom(samples_dir / "hand.usda", tmp_path / "fur.usdc", density=200, quiet=True)
    assert seen == [1]
    assert threads.worker_count() == 2
