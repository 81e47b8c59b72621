"""Build the optional compiled kernels (everything else is in pyproject.toml).

``mcsmatch.clique._kernel``, ``mcsmatch.matching._raster`` and ``mcsmatch._sensor`` are plain C
extensions (no dependency beyond the Python headers). They are optional: when one cannot be
built (no C compiler), the install goes on and ``mcsmatch.max_clique`` falls back to the
pure-Python ``"bitset"`` backend, the ``single`` matcher's raster look-ups and the sensor
model's classification to numpy (the same answers).
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "mcsmatch.clique._kernel",
            sources=["mcsmatch/clique/_kernel.c"],
            extra_compile_args=["-O3", "-std=c99"],
            optional=True,
        ),
        # the single matcher's raster look-ups (issue 11); numpy gives the same answers without
        Extension(
            "mcsmatch.matching._raster",
            sources=["mcsmatch/matching/_raster.c"],
            extra_compile_args=["-O3", "-std=c99"],
            optional=True,
        ),
        # the sensor model's endpoint classification (issue 11); numpy gives the same codes
        Extension(
            "mcsmatch._sensor",
            sources=["mcsmatch/_sensor.c"],
            extra_compile_args=["-O3", "-std=c99"],
            optional=True,
        ),
    ]
)
