"""posturemap.infra.executors: an unreachable scheduler fails fast with a clear message."""

import socket
import time

import pytest

from posturemap.infra import executors as E
from posturemap.infra.errors import PosturemapError


def test_connect_timeout_is_five_seconds():
    assert E.SCHEDULER_CONNECT_TIMEOUT_S == 5.0


def test_a_port_that_never_answers_fails_after_the_timeout():
    # accepts the TCP connection, never speaks: distributed.Client alone would wait for its handshake forever
    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(4)
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        t0 = time.monotonic()
        with pytest.raises(E.SchedulerError, match=f"cannot reach the Dask scheduler at '{address}' within 1 s"):
            E.connect(address, timeout=1.0)
        assert time.monotonic() - t0 < 4


@pytest.mark.parametrize("address", ["nonsense", "tcp://127.0.0.1:1"])
def test_bad_or_refused_addresses_raise_a_posturemap_error(address):
    with pytest.raises(PosturemapError, match="cannot reach the Dask scheduler"):
        with E.make_executor(address, label="test"):
            pass


def test_an_interrupted_pool_drops_its_queue_promptly():
    import time as _time
    from posturemap.infra import progress
    from posturemap.infra.executors import make_executor
    progress.enable(False)                     # the pool's own futures (no progress wrapper)
    t0 = _time.monotonic()
    try:
        with make_executor(workers=2) as ex:
            futures = [ex.submit(_time.sleep, 0.5) for _ in range(40)]     # 10 s of queued work on 2 workers
            futures[0].result()
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    assert _time.monotonic() - t0 < 4.0                                       # not the 10 s of the whole queue


def test_runs_tasks_here_tells_the_inline_executor_from_a_pool(monkeypatch):
    from posturemap.infra import progress
    from posturemap.infra.executors import make_executor, runs_tasks_here
    assert runs_tasks_here(None)
    for enabled in (False, True):            # wrapped in progress or not
        monkeypatch.setattr(progress, "enabled", lambda: enabled)
        with make_executor(None, 1) as ex:
            assert runs_tasks_here(ex)
        with make_executor(None, 2) as ex:
            assert not runs_tasks_here(ex)
