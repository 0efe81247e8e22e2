"""``keep_freed_memory``: a bake's allocate/free churn stops costing page faults."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt")

_CHURN = textwrap.dedent("""
    import resource, sys
    import numpy as np
    if sys.argv[1] == "keep":
        from pipeline.common import keep_freed_memory
        assert keep_freed_memory() and keep_freed_memory()      # set once, then a no-op
    def churn():   # blocks of 0.3-16 MB written and freed while the next ones live, as a bake
        a = b = None
        for i in range(300):
            a = np.ones(40_000 + (i * 7919) % 600_000)
            b = np.ones(2_000_000 // (1 + i % 5))
        return a, b
    churn()
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    churn()
    print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
""")


def _faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", _CHURN, mode], check=True, capture_output=True,
                         text=True).stdout
    return int(out.split()[-1])


def test_freed_memory_is_reused_without_page_faults():
    default, kept = _faults("default"), _faults("keep")
    # measured: 9,426 vs 0 minor page faults in the second pass of the churn
    assert kept * 5 < default, (default, kept)


def test_glibcs_functions_are_found_among_the_loaded_symbols():
    """``mallopt`` and ``malloc_trim`` come from the libc this process loaded (no
    ``ldconfig`` subprocess); a name libc lacks (musl has no ``mallopt``) gives None."""
    import platform

    from pipeline.common import _glibc, release_freed_memory

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("not glibc")
    assert _glibc("mallopt") is not None and _glibc("malloc_trim") is not None
    assert _glibc("lw_no_such_function") is None
    release_freed_memory()                                    # calls malloc_trim(0)


def test_the_heap_is_trimmed_once_a_process():
    """The first bake of a process gives back what parsing its inputs left free; a later one
    finds the previous bake's memory there, kept for it (``keep_freed_memory``)."""
    import platform

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("not glibc")
    code = ("from pipeline.common import release_freed_memory as r; "
            "print(r(), r(), r())")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True).stdout
    assert out.split() == ["True", "False", "False"]
