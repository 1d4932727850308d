"""Studies on top of the engines: parameter sweeps and the calibration of the contact parameters,
each split into its plan (:mod:`.sweep_plan`, :mod:`.calibration_plan`), its execution
(:mod:`.sweep_run`, :mod:`.calibration_run`) and its report (:mod:`.sweep_report`,
:mod:`.calibration_report`); the CLI handlers and the names as before are :mod:`demval.sweep`'s
and :mod:`demval.calibrate`'s."""
