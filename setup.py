"""Build of the compiled LPI kernel; everything else is declared in pyproject.toml.

The extension is optional: where it cannot be compiled (no C compiler), aerotri installs
without it and solves relative orientations with the numpy engine (same results, slower;
``aerotri --version`` says which one is in use).
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("aerotri.relative._lpi", ["aerotri/relative/_lpi.c"],
                             extra_compile_args=["-O3", "-ffp-contract=off"], optional=True),
                   # the Schur bundle engine's kernel (aerotri/adjust/engine.py; optional too)
                   Extension("aerotri.adjust._schur", ["aerotri/adjust/_schur.c"],
                             extra_compile_args=["-O3", "-ffp-contract=off"], optional=True)])
