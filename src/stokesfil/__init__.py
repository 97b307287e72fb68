"""stokesfil: flexible filaments in Stokes flow with non-local slender-body theory.

Public entry points: ``simulate(config) -> Result``, ``load(path) -> Result``.
"""

__version__ = "0.1.0"

__all__ = ["Result", "__version__", "load", "simulate"]


def __getattr__(name):  # lazy, so that light submodules (config, cli) import fast
    if name in ("simulate", "load"):
        from stokesfil import api

        return getattr(api, name)
    if name == "Result":
        from stokesfil.result import Result

        return Result
    raise AttributeError(f"module 'stokesfil' has no attribute {name!r}")
