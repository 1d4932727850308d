"""Unit quaternions: the contract's (:mod:`demval.contract.quaternion`), under refdem's old name."""
from demval.contract.quaternion import (conjugate, from_rotation_vector, multiply, normalize,  # noqa: F401
                                        rotation_angle, to_matrix)
