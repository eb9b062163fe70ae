"""Build step of ``pip install .``: compile the native kernel into the package.

Everything else about the project is in pyproject.toml. The kernel is a plain shared library
loaded through ctypes and registered with XLA's FFI at run time (not a Python extension
module); it is compiled here with the system C++ compiler against the FFI headers vendored in
``jaxqnav/kernels/include``, because jax is not installed in pip's isolated build environment.
Without a compiler (or when the build fails) the install goes on: jaxqnav then builds the kernel
on first use, or runs the JAX path (``jaxqnav envs --verbose`` says which).
"""

import importlib.util
import os

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.dist import Distribution


def _kernel_build_module():
    # the build helpers without importing jaxqnav (which imports jax)
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "jaxqnav", "kernels", "_build.py")
    spec = importlib.util.spec_from_file_location("jaxqnav_kernel_build", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class BuildPyWithKernel(build_py):
    def run(self):
        super().run()
        if self.editable_mode or os.environ.get("JAXQNAV_SKIP_KERNEL_BUILD") == "1":
            return  # an editable install builds on first use, into the cache
        report = _kernel_build_module().build_installed(os.path.join(self.build_lib, "jaxqnav", "kernels"))
        print(report)


class BinaryDistribution(Distribution):
    """The wheel holds a compiled library: tag it for this platform."""

    def has_ext_modules(self):
        return True


setup(cmdclass={"build_py": BuildPyWithKernel}, distclass=BinaryDistribution)
