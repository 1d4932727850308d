"""Contact tables: YADE's interaction container, one table per shape combination.

A table holds every *potential* pair the collider found (``id1``, ``id2``) and, for those that
are *real* contacts, their history: the contact normal of the previous step, the shear force,
the stiffnesses frozen at creation (yade-formulas §0, §2.1). When the collider searches again the
pairs change; :meth:`ContactTable.set_pairs` carries the history of every real contact over, so
no shear force or reference orientation is ever lost by a re-search.

History is a dict of arrays with one row per pair: laws may register more fields (rolling
reference orientations, adhesion...) and they are carried over the same way.
"""
from __future__ import annotations

import numpy as np

#: history fields every frictional contact has: name -> trailing shape
BASE_FIELDS: dict[str, tuple[int, ...]] = {
    "normal": (3,),  # contact normal of the last geometry update, from body 1 to body 2
    "shear_force": (3,),  # Fs on body 2 [N]
    "kn": (),  # [N/m]
    "ks": (),  # [N/m]
    "tan_phi": (),  # tangent of the contact friction angle
    "un": (),  # penetration depth of the last update [m] (> 0 = overlap)
    "normal_force": (3,),  # Fn on body 2 of the last update [N]
    "contact_point": (3,),  # [m]
}


class ContactTable:
    """Potential pairs of one shape combination and the history of the real ones.

    Attributes
    ----------
    id1, id2 : (P,) int64 body ids; for box–sphere pairs id1 is the box (as in YADE)
    real : (P,) bool, True where the pair is a contact
    history : dict name -> (P, ...) arrays (see ``BASE_FIELDS``); meaningful where ``real``
    """

    def __init__(self, name: str, fields: dict[str, tuple[int, ...]] | None = None):
        self.name = name
        self.fields = dict(BASE_FIELDS if fields is None else fields)
        self.id1 = np.zeros(0, np.int64)
        self.id2 = np.zeros(0, np.int64)
        self.real = np.zeros(0, bool)
        self.history = {k: np.zeros((0, *shape)) for k, shape in self.fields.items()}

    def __len__(self) -> int:
        return len(self.id1)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.history[name]

    def add_field(self, name: str, shape: tuple[int, ...] = (), fill: float = 0.0) -> None:
        """Register one more history field (e.g. by a rolling law)."""
        if name not in self.history:
            self.fields[name] = shape
            self.history[name] = np.full((len(self), *shape), fill)

    @staticmethod
    def _keys(id1: np.ndarray, id2: np.ndarray) -> np.ndarray:
        return id1.astype(np.int64) * (1 << 31) + id2.astype(np.int64)

    def set_pairs(self, pairs: np.ndarray) -> None:
        """Replace the potential pairs by ``pairs`` (Q,2), keeping the history of real contacts.

        A real contact missing from ``pairs`` is kept as well (the collider's lists are a superset
        of the contacts by construction; this makes it so by definition).
        """
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        keep = np.flatnonzero(self.real)
        old_keys = self._keys(self.id1[keep], self.id2[keep])
        new_keys = self._keys(pairs[:, 0], pairs[:, 1])
        missing = ~np.isin(old_keys, new_keys)
        if missing.any():
            extra = np.stack((self.id1[keep][missing], self.id2[keep][missing]), axis=1)
            pairs = np.concatenate((pairs, extra))
            new_keys = np.concatenate((new_keys, old_keys[missing]))
            order = np.argsort(new_keys, kind="stable")
            pairs, new_keys = pairs[order], new_keys[order]
        # old real contacts are sorted by key (tables are always kept sorted), so searchsorted works
        pos = np.searchsorted(new_keys, old_keys)
        history = {}
        for name, shape in self.fields.items():
            arr = np.zeros((len(pairs), *shape))
            arr[pos] = self.history[name][keep]
            history[name] = arr
        real = np.zeros(len(pairs), bool)
        real[pos] = True
        self.id1, self.id2 = pairs[:, 0].copy(), pairs[:, 1].copy()
        self.real, self.history = real, history

    def erase(self, idx: np.ndarray) -> None:
        """Contacts ``idx`` end: they stay potential pairs with a fresh (zero) history."""
        self.real[idx] = False
        for arr in self.history.values():
            arr[idx] = 0.0

    def real_ids(self) -> np.ndarray:
        return np.flatnonzero(self.real)
