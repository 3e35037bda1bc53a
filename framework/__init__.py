"""frictional-families: contracts and machinery (no physics model lives here)."""
__version__ = "0.1.0"
