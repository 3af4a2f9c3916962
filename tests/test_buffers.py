"""solver.buffers.BufferPool: an array is handed out again only when nothing outside the
pool references it (a matrix on it, a view of it), and zeros() zeroes a reused one."""

import numpy as np
import scipy.sparse as sp

from solver.buffers import BufferPool

SIZE = 64


def test_an_array_nothing_holds_is_reused_and_zeroed():
    pool = BufferPool(keep=2, min_size=1)
    a = pool.zeros(SIZE)
    a[:] = 7.0
    first = id(a)
    del a
    b = pool.zeros(SIZE)
    assert id(b) == first and pool.reused == 1
    assert not b.any()


def test_an_array_held_by_a_matrix_or_a_view_is_not_reused():
    pool = BufferPool(keep=4, min_size=1)
    data = pool.zeros(SIZE)
    data[:] = 1.0
    matrix = sp.csr_matrix((data, np.arange(SIZE), np.arange(SIZE + 1)), shape=(SIZE, SIZE))
    view = pool.zeros(SIZE)[: SIZE // 2]  # only the view keeps this one
    del data
    other = pool.zeros(SIZE)
    assert other is not matrix.data and other is not view.base
    assert np.all(matrix.data == 1.0)  # the matrix's entries were not zeroed under it
    assert pool.made == 3 and pool.reused == 0
    del matrix, view
    assert pool.zeros(SIZE) is not other  # one of the two released ones
    assert pool.reused == 1


def test_small_or_differently_sized_arrays_are_always_new():
    pool = BufferPool(keep=2, min_size=SIZE)
    small = pool.zeros(SIZE - 1)
    del small
    assert pool.made == 0
    a = pool.zeros(SIZE)
    del a
    b = pool.zeros(2 * SIZE)
    assert pool.reused == 0 and pool.made == 2
    del b
    assert pool.zeros(SIZE).size == SIZE and pool.reused == 1


def test_the_pool_keeps_at_most_keep_arrays():
    pool = BufferPool(keep=1, min_size=1)
    held = [pool.zeros(SIZE) for _ in range(3)]
    assert pool.made == 3
    del held
    pool.zeros(SIZE)
    pool.zeros(SIZE)  # the kept one was released again by the line above
    assert pool.reused == 2 and pool.made == 3
