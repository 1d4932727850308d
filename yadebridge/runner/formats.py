"""The job and output formats of the runner: names, file names, series keys and the error type
(shared with yadebridge.job, which re-exports them)."""



JOB_FORMAT = "demval-yade-job/1"
SUMMARY_FORMAT = "demval-yade-summary/1"
FINAL_STATE_FORMAT = "demval-yade-final-state/1"
RECORDS_FILE = "records.npz"
FINAL_STATE_FILE = "final_state.json"
SUMMARY_FILE = "summary.json"
PROGRESS_TAG = "DEMVAL-PROGRESS"
STEP_COMMAND = "demval_step()"
EXIT_BAD_JOB = 2

SHAPES = ("sphere", "box")
TIMESTEPPERS = ("fixed", "global_stiffness")
DOF_LETTERS = "xyzXYZ"
#: series stored in records.npz besides the ``yade_energy_<key>`` ones, each of shape (R,)
SERIES_KEYS = ("time", "step", "dt", "kinetic_energy", "elastic_energy_normal",
               "elastic_energy_shear", "n_contacts")
#: per-body arrays stored in records.npz when record_bodies is true, (R, N, 3) / (R, N, 4)
BODY_KEYS = ("pos", "vel", "angvel", "force", "torque", "orientation")
YADE_ENERGY_PREFIX = "yade_energy_"
#: relative tolerance on |q| = 1 for job orientations
QUATERNION_NORM_TOL = 1e-6


class JobError(ValueError):
    """Invalid job file; the message names the file, the field and the allowed values."""
