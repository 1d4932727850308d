"""Contact laws (YADE's Law2 family)."""
from refdem.laws.cundall_strack import CundallStrack

__all__ = ["CundallStrack"]
