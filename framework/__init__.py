"""frictional-families: contracts and machinery (no physics model lives here).

``framework.open(url)`` opens a result database for Python use (see
:mod:`framework.api`); it is imported on first use, so ``import framework``
stays light.
"""
__version__ = "0.1.0"


def __getattr__(name):
    if name in ("open", "Database"):
        from framework import api

        return getattr(api, name)
    raise AttributeError(f"module 'framework' has no attribute {name!r}")
