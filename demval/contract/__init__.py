"""The run contract both engines share: NumPy and the standard library only, nothing of ours.

A leaf layer (docs/architecture.md): refdem, yadebridge and the case schema depend on it; it
depends on no engine, no orchestration, no pandas or h5py.

* :mod:`~demval.contract.fields` — the field tables: DOF letters, wall names, series names,
  contact history fields (moment law, Hertz–Mindlin, restarts), the "auto" body-recording limit;
* :mod:`~demval.contract.bodies` — the typed body state and the mass properties of the shapes;
* :mod:`~demval.contract.materials` — the material arrays (``None`` where a quantity is absent);
* :mod:`~demval.contract.run` — the resolved run an engine is given;
* :mod:`~demval.contract.results_format` — the results file's format constants and root attributes.
"""
