"""One BLAS thread inside the block for every OpenBLAS loaded (numpy's and scipy's), as before after it."""

import ctypes

from autoinsert import blas


def test_every_openblas_runs_one_thread_inside_the_block_and_is_restored_after():
    libs = blas._find()
    assert len(libs) == 2, "numpy's and scipy's OpenBLAS (the wheels' own) are found"
    before = [getter() for _, getter in libs]
    try:
        for setter, _ in libs:
            setter(ctypes.c_int(2))
        with blas.one_blas_thread():
            assert [getter() for _, getter in blas._find()] == [1, 1]
        assert [getter() for _, getter in libs] == [2, 2]
    finally:
        for (setter, _), n in zip(libs, before):
            setter(ctypes.c_int(n))
