"""Contact laws (YADE's Law2 family) and the registry of contact models.

``CONTACT_MODELS`` maps a case's ``[contact] model`` to the settings class of that law (None: the
linear law, built by :func:`refdem.engines.contact_loop` itself). A settings object is built from
the case's ``Contact`` (``from_contact``) and gives the loop what it needs: ``fields`` (history
fields besides the base ones), ``physics()`` (the Ip2 functor) and ``law(scene)`` (the Law2
functor). A new law is one module here, its physics beside :mod:`refdem.physics`, and one entry.
"""
from refdem.laws.cundall_strack import CundallStrack
from refdem.physics_hertz import HertzMindlinSettings

CONTACT_MODELS = {"linear": None, "hertz_mindlin": HertzMindlinSettings}

__all__ = ["CundallStrack", "CONTACT_MODELS"]
