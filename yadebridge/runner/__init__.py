"""Fixed YADE runner: builds a scene from a JSON job file, runs it and writes the results.

This package runs INSIDE the ``yade`` executable (Debian's ``yade`` 2023.02a, system Python 3.11
with NumPy and the standard library only), started by path::

    yade -j1 -x -n yadebridge/runner/__main__.py job.json   # sys.argv == [__main__.py, job.json]

``__main__.py`` imports this directory as a package under a private name (YADE's Python has
neither this repository's other packages nor h5py, which ``yadebridge/__init__.py`` needs) and
calls :func:`.main.main`. Every module imports only NumPy, the standard library and its
siblings (relatively), and nothing from YADE at import time, so an ordinary Python imports them
as ``yadebridge.runner.<module>`` for the unit tests (``from yadebridge.runner.schema import
validate_job``).

It is a fixed program: no code is ever built from values of the job. Every parameter is read from
the JSON job file (format ``demval-yade-job/1``, schema in :func:`.schema.validate_job`), strings
from the job (case and material names) are only stored and echoed, and the only ``PyRunner``
command is the constant ``'demval_step()'`` which calls :func:`.main.demval_step`.

Modules (each one concern; imports run downwards only)
    formats       format names, output file names, series keys, JobError
    schema        validate_job: the job schema's one home
    lab_schema    the job key "lab": triaxial / biaxial and shear-box protocols
    mindlin       the Hertz-Mindlin law's Ip2 attributes, energies and arrays
    measures      record physics in NumPy: energies, overlaps, box extents, the escape rule
    lab_measures  laboratory measurements in NumPy: strains, stresses, Love-Weber, series rows
    state         reading YADE's bodies and contacts into NumPy
    files         atomic JSON / npz output
    records       the records container and the monitors
    tsc           TriaxialStressController settings, stages, the laboratory driver
    shear         the shear-box stop rules, the Kinem engines, the shear driver
    scene         materials, bodies, engines and restart contacts inside YADE
    main          the run (records, monitors, drivers, outputs) and the entry point

    (u/h0 from the top plate's x), unbalanced with stress_tolerance (|F_top,y/S - goal| <= tol goal,
    then ``utils.unbalancedForce()``), max_steps. Records: :data:`SHEAR_SERIES_KEYS`
    (:func:`shear_series`) and ``yade_unbalanced_force``; the summary's ``lab.stages[*].tsc``
    holds the Kinem engine's attributes read back from YADE.

Outputs in ``output_dir`` (all written to a temporary name and moved into place with
``os.replace``, so readers never see half a file)
    ``records.npz`` — series arrays (R,) and, with ``record_bodies``, ``pos, vel, angvel, force,
    torque`` (R, N, 3) and ``orientation`` (R, N, 4) as w, x, y, z; rewritten every
    ``flush_every_s`` seconds and at the end. ``final_state.json`` — bodies and every real contact
    (restart input). ``summary.json`` — status, message, steps, time, wall time, YADE version,
    threads (and ``lab`` for laboratory runs). Final states also list every material's current
    friction angle. Progress: a line ``DEMVAL-PROGRESS <step> <total>`` on stdout about every
    second.

Remote-access ports
    Every ``yade`` process opens a TCP Python prompt (first free port from 9000 up) and an XML-RPC
    info server (first free port from 21000 up), both bound to all interfaces
    (``yade/remote.py: runServers``, called by ``/usr/bin/yade`` before the script runs; only
    skipped in MPI mode). Ports are chosen by trying ``bind`` on successive ports, which the kernel
    makes atomic, so concurrent runs simply get different ports. The runner shuts both servers
    down at startup (:func:`close_remote_servers`), so nothing listens while the simulation runs;
    the ports it closed are listed in the summary.

Threads
    ``yade -jN`` with N > 1 parallelises the interaction loop with OpenMP; the force summation
    order then changes from run to run and results are *not* reproducible (yade-formulas §0). Use
    ``-j1`` (the default of ``yadebridge.process.run_yade_job``) for comparisons.

Exit codes: 0 = finished (status "ok" or "unstable" in the summary), 2 = invalid job file,
1 = any other error (partial records are still written).
"""
