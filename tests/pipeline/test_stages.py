"""The concurrent stages: order, held-back items, errors named by stage, shared threads."""

import pytest

from pipeline._stages import Pipeline, Stage, StageError


def _stages(log, fail_in=None):
    def source(_):
        yield from range(10)

    def double(x):
        if fail_in == "double" and x == 5:
            raise ValueError("five")
        yield 2 * x

    held = []

    def hold_odd(x):  # holds the doubles of odd numbers back until the end, like the solve's warm-up
        if x % 4 == 2:
            held.append(x)
            return
        yield x

    def release():
        yield from held

    def sink(x):
        if fail_in == "sink" and x == 8:
            raise ValueError("eight")
        log.append(x)
        yield x

    return [Stage("source", source), Stage("double", double), Stage("hold", hold_odd, flush=release),
            Stage("sink", sink)]


@pytest.mark.parametrize("together", [(), ("hold",), ("double", "hold", "sink")])
def test_every_item_arrives_in_order_held_ones_at_the_end(together):
    log = []
    pipe = Pipeline(_stages(log), depth=2, together=together)
    pipe.run()
    assert log == [0, 4, 8, 12, 16, 2, 6, 10, 14, 18]
    assert {n: s.items for n, s in pipe.stats.items()} == {"source": 10, "double": 10, "hold": 10, "sink": 10}


@pytest.mark.parametrize("together", [(), ("double", "hold", "sink")])
@pytest.mark.parametrize("where", ["double", "sink"])
def test_a_failure_names_its_stage_even_in_a_shared_thread(together, where):
    pipe = Pipeline(_stages([], fail_in=where), depth=2, together=together)
    with pytest.raises(StageError) as info:
        pipe.run()
    assert info.value.stage == where and isinstance(info.value.error, ValueError)


def test_sequential_baseline_gives_the_same_items():
    log = []
    Pipeline(_stages(log)).run_sequential()
    assert sorted(log) == [0, 2, 4, 6, 8, 10, 12, 14, 16, 18]


def test_a_background_make_runs_beside_the_caller_and_hands_on_its_result_or_error():
    # Background makes a stage's resource (the tracker, the spring mesh) while other work
    # goes on: make() runs in another thread, before result() is asked for; result() gives
    # what it made, or raises the very error it raised, in the thread that asks; wait()
    # only waits.
    import threading

    from pipeline._stages import Background

    began = threading.Event()
    where = []

    def make():
        where.append(threading.get_ident())
        began.set()
        return "made"

    job = Background(make, "test")
    assert began.wait(5.0)  # started without result() being called
    assert job.result() == "made" and where[0] != threading.get_ident()

    failure = ValueError("no models")

    def broken():
        raise failure

    job = Background(broken, "test")
    job.wait()  # only waits: a run that ends on another error does not raise this one
    with pytest.raises(ValueError) as caught:
        job.result()
    assert caught.value is failure
