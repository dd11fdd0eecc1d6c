"""The supervised child process that Dask workers run each study run in
(:mod:`mpcbench.study.isolated`): every way a call can end, and the child replaced after a loss."""

from __future__ import annotations

import math
import operator
import os
import threading
import time

import numpy as np
import pytest

from mpcbench.study.isolated import Child, Lost

pytestmark = pytest.mark.fault


@pytest.fixture
def child():
    c = Child(memory_limit=int(0.5e9))
    yield c
    c.close()


def _lost(child: Child, fn, *args, timeout: float | None = 60) -> Lost:
    with pytest.raises(Lost) as info:
        child.call(fn, *args, timeout=timeout)
    return info.value


def test_a_call_returns_its_result_and_the_child_is_kept(child):
    assert child.call(operator.add, 2, 3, timeout=60) == 5
    pid = child._proc.pid
    assert child.call(np.arange, 4, timeout=60).tolist() == [0, 1, 2, 3]
    assert child._proc.pid == pid


def test_each_loss_is_named_and_the_next_call_gets_a_new_child(child):
    lost = _lost(child, os._exit, 3)
    assert lost.status == "crashed" and "exited with code 3" in lost.reason
    lost = _lost(child, os.abort)
    assert lost.status == "crashed" and "SIGABRT" in lost.reason
    lost = _lost(child, time.sleep, 30, timeout=1.0)
    assert lost.status == "time_limit" and "within 1 s" in lost.reason
    lost = _lost(child, math.sqrt, -1.0)
    assert lost.status == "error" and "ValueError" in lost.reason
    lost = _lost(child, np.ones, 2 ** 27)  # 1 GB touched, over the 0.5 GB limit
    assert lost.status == "memory" and "0.5 GB" in lost.reason
    assert child.call(operator.mul, 6, 7, timeout=60) == 42


def test_a_result_that_cannot_be_sent_back_is_an_error(child):
    lost = _lost(child, threading.Lock)  # a lock cannot be pickled
    assert lost.status == "error" and "could not be sent back" in lost.reason
    assert child.call(operator.add, 1, 1, timeout=60) == 2
