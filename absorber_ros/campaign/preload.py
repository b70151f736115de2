"""Imported once by the local pool's forkserver: every worker forked from it starts with the
modules imported and the compiled kernels loaded (about 0.5-1 s a worker otherwise)."""

from . import worker  # noqa: F401
from .executors import _warm

_warm()
