"""Studies on top of the engines: parameter sweeps (:mod:`demval.sweep`) and the calibration of
the contact parameters, split into its plan (:mod:`.calibration_plan`), its execution
(:mod:`.calibration_run`) and its report (:mod:`.calibration_report`); the CLI handlers are
:mod:`demval.calibrate`'s."""
