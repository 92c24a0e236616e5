"""The 2-thread ceiling of this machine for a numba ``prange`` (issue 16 goal 4, bench_results.txt).

A prange over 64 items of pure arithmetic (20,000 ``sin`` each), then the same with one
36-float allocation per inner iteration, against the serial loop (``python
tools/parallel_ceiling.py``, ~10 s). The speedups bound what the batched env's kernel, a
prange over its envs, can gain from the second thread here.
"""

from __future__ import annotations

import time

import numba
import numpy as np
from numba import njit, prange


@njit(cache=False)
def _work(x: float, n: int) -> float:
    s = 0.0
    for k in range(n):
        s += np.sin(x + k * 1e-3) * 1e-3
    return s


@njit(cache=False)
def _work_alloc(x: float, n: int) -> float:
    s = 0.0
    for k in range(n):
        a = np.empty(36)  # the size of a 6x6 matrix, as the kernels' scratch arrays
        a[0] = np.sin(x + k * 1e-3)
        s += a[0] * 1e-3
    return s


@njit(parallel=True, cache=False)
def _parallel(xs, n, out, alloc):  # noqa: ANN001, ANN202
    for i in prange(xs.shape[0]):
        out[i] = _work_alloc(xs[i], n) if alloc else _work(xs[i], n)


@njit(cache=False)
def _serial(xs, n, out, alloc):  # noqa: ANN001, ANN202
    for i in range(xs.shape[0]):
        out[i] = _work_alloc(xs[i], n) if alloc else _work(xs[i], n)


def _seconds(fn, *args) -> float:  # noqa: ANN001
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def main() -> None:
    xs = np.linspace(0.0, 1.0, 64)
    out = np.empty(64)
    for alloc in (False, True):
        _parallel(xs, 10, out, alloc)  # compile
        _serial(xs, 10, out, alloc)
        ser = [_seconds(_serial, xs, 20000, out, alloc) for _ in range(7)]
        par = [_seconds(_parallel, xs, 20000, out, alloc) for _ in range(7)]
        s, p = float(np.median(ser)), float(np.median(par))
        print(f"allocation per iteration {alloc}: serial {s * 1e3:.1f} ms, parallel {p * 1e3:.1f} ms, "
              f"speedup {s / p:.2f}x ({numba.get_num_threads()} threads, layer {numba.threading_layer()})")


if __name__ == "__main__":
    main()
