"""The kernels' borrowed views (``carve``, ``borrow``) and the dispatch-free step (``jit.entry_point``)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from topobench.mapping import fast
from topobench.mapping.carve import borrow
from topobench.mapping.jit import entry_point
from topobench.mapping.policy import Policy


@njit
def _cut2(buf, off, a, b, i, j, value):
    """Write ``value`` at ``[i, j]`` of the (a, b) view at ``off`` and read it back through ``buf``."""
    view, end = fast._cut(buf, off, (a, b))
    view[i, j] = value
    return end, buf[off + i * b + j], view.shape[0], view.shape[1]


@njit
def _cut3_sum(buf, off, a, b, c):
    view, _ = fast._cut(buf, off, (a, b, c))
    s = 0
    for i in range(a):
        for j in range(b):
            for k in range(c):
                s += view[i, j, k] * (1 + i + 7 * j + 31 * k)
    return s


@njit
def _borrowed_sum(arr):
    view = borrow(arr)
    return view.sum(), view.shape[0], view.shape[1]


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 9), st.integers(1, 5), st.integers(1, 5), st.integers(1, 4), st.data())
def test_a_carved_view_is_the_slice_reshaped(off, a, b, c, data):
    buf = np.arange(off + a * b * c + 3, dtype=np.int32)
    want = buf[off : off + a * b * c].reshape(a, b, c)
    weights = 1 + np.arange(a)[:, None, None] + 7 * np.arange(b)[None, :, None] + 31 * np.arange(c)[None, None, :]
    assert _cut3_sum(buf, off, a, b, c) == int((want * weights).sum())
    i, j = data.draw(st.integers(0, a - 1)), data.draw(st.integers(0, b - 1))
    end, back, ra, rb = _cut2(buf, off, a, b, i, j, -5)
    assert (end, back, ra, rb) == (off + a * b, -5, a, b)  # a view: written through to the buffer
    assert buf[off + i * b + j] == -5


@pytest.mark.parametrize("off, a, b", [(0, 3, 4), (5, 2, 3), (-1, 1, 1)])
def test_a_view_past_its_buffer_is_refused(off, a, b):
    buf = np.zeros(10, np.int64)
    with pytest.raises(IndexError, match="runs past its buffer"):
        _cut2(buf, off, a, b, 0, 0, 1)


def test_a_borrowed_array_is_the_array():
    arr = np.arange(12.0).reshape(3, 4)[:, 1:]  # not contiguous: strides kept
    assert _borrowed_sum(arr) == (arr.sum(), 3, 3)


def test_the_step_skips_the_dispatcher_and_matches_it():
    """The engine calls ``_step``'s compiled entry point; stepping through the dispatcher gives the same set."""
    a = fast.FastEngine(Policy(n=8), 3, None)
    b = fast.FastEngine(Policy(n=8), 3, None)
    assert a._step_fn is not fast._step  # numba's interface is as this engine expects
    b._step_fn = fast._step
    for r, d in [(1, 3), (2, 3), (0, 3), (1, 3), (2, 3), (1, 3), (1, 3), (2, 3)]:
        assert a.step(r, d, None) == b.step(r, d, None)
    assert a.export() == b.export()


def test_an_entry_point_for_types_never_compiled_is_the_dispatcher():
    @njit
    def twice(x):
        return 2 * x

    assert entry_point(twice, (np.zeros(3),)) is twice  # not compiled yet
    twice(np.zeros(3))
    ep = entry_point(twice, (np.zeros(3),))
    assert ep is not twice and (ep(np.ones(2)) == 2).all()
    assert entry_point(twice, (np.zeros(3, np.int32),)) is twice  # another signature
