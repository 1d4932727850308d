"""demval: verification of Discrete Element Method simulations.

One case file (``cases/*.toml``, see ``docs/cases.md``) runs on two engines, the reference
solver ``refdem`` and YADE through ``yadebridge``; ``validation`` compares their results.
"""

__version__ = "0.1.0"
