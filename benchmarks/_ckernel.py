"""Plain C kernels compiled on the spot, for side-by-side measurements in the benchmarks.

``compile_c(source, name)`` builds ``source`` with the machine's C compiler (``cc`` or
``gcc``: ``-O3 -march=native -ffast-math``, and ``-fopenmp`` for the threaded variants) into a
shared library in a temporary folder and returns it loaded with ctypes, or ``None`` with a
message when no compiler is found or the build fails (the benchmark then skips its C line).
"""

from __future__ import annotations

import ctypes
import functools
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

FLAGS = ["-O3", "-march=native", "-ffast-math", "-fPIC", "-shared"]


def compile_c(source: str, name: str, openmp: bool = False) -> ctypes.CDLL | None:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        print(f"# {name}: no C compiler (cc / gcc) on PATH, C kernel skipped")
        return None
    folder = Path(tempfile.mkdtemp(prefix="ogm2pgbm_bench_"))
    src, lib = folder / f"{name}.c", folder / f"{name}.so"
    src.write_text(source)
    cmd = [cc, *FLAGS, *(["-fopenmp"] if openmp else []), str(src), "-o", str(lib), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        print(f"# {name}: the C build failed ({done.stderr.strip().splitlines()[-1:]}), skipped")
        return None
    return ctypes.CDLL(str(lib))


def ptr(a: np.ndarray, ctype=ctypes.c_float):
    """A ctypes pointer to a C-contiguous numpy array (kept alive by the caller)."""
    assert a.flags.c_contiguous
    return a.ctypes.data_as(ctypes.POINTER(ctype))


LIKELIHOOD_FIELD = r"""
#include <math.h>
#include <stdint.h>
/* AMCL's likelihood field on a per-cell table of pz^3 (the last entry for endpoints off the
   map): out[i] = log(1 + sum_b table[cell(particle i, beam b)]) over the used beams, as
   ogm2pgbm_jax.filters.sensor.likelihood_field computes it (float32, floor of the cell
   coordinates). */
void likelihood_field(const float *particles, int64_t n, const float *bx, const float *by,
                      const uint8_t *use, int64_t nb, const float *table, int64_t h, int64_t w,
                      float ox, float oy, float res, float *out)
{
#ifdef _OPENMP
#pragma omp parallel for schedule(static)
#endif
    for (int64_t i = 0; i < n; ++i) {
        const float u = (particles[3 * i] - ox) / res, v = (particles[3 * i + 1] - oy) / res;
        const float s = sinf(particles[3 * i + 2]), c = cosf(particles[3 * i + 2]);
        float acc = 0.0f;
        for (int64_t b = 0; b < nb; ++b) {
            if (!use[b]) continue;
            const float fu = floorf(u + c * bx[b] - s * by[b]);
            const float fv = floorf(v + s * bx[b] + c * by[b]);
            const int inside = fu >= 0 && fu < w && fv >= 0 && fv < h;
            const int64_t idx = inside ? (int64_t)fv * w + (int64_t)fu : h * w;
            acc += table[idx];
        }
        out[i] = log1pf(acc);
    }
}
"""


@functools.cache
def likelihood_field_kernel(openmp: bool = False):
    """The C likelihood field as a Python function of numpy arrays, or None (built once per
    process and variant)."""
    lib = compile_c(LIKELIHOOD_FIELD, "likelihood_field_omp" if openmp else "likelihood_field",
                    openmp=openmp)
    if lib is None:
        return None
    f = lib.likelihood_field
    f.restype = None
    f.argtypes = [ctypes.POINTER(ctypes.c_float), ctypes.c_int64, ctypes.POINTER(ctypes.c_float),
                  ctypes.POINTER(ctypes.c_float), ctypes.POINTER(ctypes.c_uint8), ctypes.c_int64,
                  ctypes.POINTER(ctypes.c_float), ctypes.c_int64, ctypes.c_int64, ctypes.c_float,
                  ctypes.c_float, ctypes.c_float, ctypes.POINTER(ctypes.c_float)]

    def run(particles, bx, by, use, table, shape, origin, res, out):
        f(ptr(particles), len(particles), ptr(bx), ptr(by), ptr(use, ctypes.c_uint8), len(bx),
          ptr(table), shape[0], shape[1], float(origin[0]), float(origin[1]), float(res), ptr(out))
        return out

    return run
