"""Build of the optional compiled kernel (``lw_usd.hbspline._kernels``); the project's metadata
is in pyproject.toml.

The kernel must give the same bits as the numpy path it replaces, so it is compiled without
floating-point contraction (no fused multiply-add) and without fast-math. Two flags that change
no value let the compiler vectorize the normals: no errno from sqrtf (its argument is never
negative: it is the inline instruction), and no trapping math (selects and comparisons may be
evaluated on whole vectors; only the floating-point exception flags could differ). They come
after -fno-fast-math, which would turn errno back on. It is optional: where no C compiler is
found the build goes on without it and the numpy path is used.
"""

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

_FLAGS = {
    "unix": ["-O3", "-ffp-contract=off", "-fno-fast-math", "-fno-math-errno",
             "-fno-trapping-math"],
    "mingw32": ["-O3", "-ffp-contract=off", "-fno-fast-math", "-fno-math-errno",
                "-fno-trapping-math"],
    "msvc": ["/O2", "/fp:precise"],
}


class _BuildExt(build_ext):
    def build_extensions(self):
        flags = _FLAGS.get(self.compiler.compiler_type, [])
        for ext in self.extensions:
            ext.extra_compile_args = list(flags)
        super().build_extensions()


setup(
    ext_modules=[Extension("lw_usd.hbspline._kernels", ["lw_usd/hbspline/_kernels.c"],
                           optional=True)],
    cmdclass={"build_ext": _BuildExt},
)
