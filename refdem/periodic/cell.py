"""The periodic cell: its shape, its deformation, and the images of bodies across it.

The cell is YADE's ``Cell`` (core/Cell.hpp, core/Cell.cpp; docs/periodic.md §1). Its base vectors are the
*columns* of ``hsize`` (H); ``trsf`` (F) is the deformation gradient accumulated since the start;
``vel_grad`` (L) the imposed velocity gradient. All three are full 3x3 matrices: an off-diagonal L
is simple shear.

Per step, before any engine runs (YADE ``Scene::moveToNextTimeStep`` prologue,
``Cell::integrateAndUpdate``)::

    F <- F + dt L F                         (P1)
    H_prev <- H ;  H <- H + dt L H          (P2)
    S = L H_prev                            (P3, the matrix of the shift velocity)

Positions are never wrapped (YADE keeps ``State.pos`` unwrapped as well): a contact between body 1
and the image of body 2 shifted by the integer cell distance ``c`` (YADE ``Interaction.cellDist``)
has the branch and the relative velocity (pkg/dem/Ig2_Sphere_Sphere_ScGeom.cpp, pkg/dem/ScGeom.cpp)::

    shift2   = H c                          (P4)
    shiftVel = L H_prev c = S c             (P5)

Array shapes: positions and vectors (N,3); cell distances (A,3) integers stored as floats.
"""
from __future__ import annotations

import itertools
import math

import numpy as np

#: the 27 integer offsets {-1, 0, 1}^3 searched around a rounded cell distance
_NEIGHBOUR_OFFSETS = np.array(list(itertools.product((-1, 0, 1), repeat=3)), dtype=float)

#: YADE ``Cell.homoDeform`` values: 0 none, 1 velocity jump only, 2 jump and convective term (default)
HOMO_DEFORM_MODES = (0, 1, 2)


class PeriodicCell:
    """A periodic cell with a velocity gradient (YADE ``Cell``).

    Parameters
    ----------
    hsize : (3,3) base vectors as columns [m] (a box: ``np.diag(size)``); det > 0.
    vel_grad : (3,3) velocity gradient L [1/s]; effective from the first Newton step, as YADE's
        ``O.cell.velGrad = L`` before the first step (the assignment is deferred to Newton).
    homo_deform : YADE ``Cell.homoDeform`` (0, 1 or 2 = default).

    Attributes
    ----------
    hsize, prev_hsize, trsf, vel_grad, prev_vel_grad : (3,3)
    next_vel_grad : (3,3) or None, a velocity gradient Newton applies at its next call (YADE
        ``Cell.nextVelGrad``, set by :meth:`set_vel_grad`); engines that write ``vel_grad`` in
        place (the triaxial controller) act in the current step.
    """

    def __init__(self, hsize, vel_grad=None, homo_deform: int = 2):
        hsize = np.array(hsize, dtype=float)
        if hsize.shape == (3,):
            hsize = np.diag(hsize)
        if hsize.shape != (3, 3) or not np.all(np.isfinite(hsize)):
            raise ValueError(f"cell hsize: expected a finite (3,3) matrix or 3 box sizes, got shape {hsize.shape}")
        if not np.linalg.det(hsize) > 0.0:
            raise ValueError("cell hsize: the base vectors (columns) must have a positive determinant (volume)")
        if homo_deform not in HOMO_DEFORM_MODES:
            raise ValueError(f"cell homo_deform: {homo_deform!r} not in {HOMO_DEFORM_MODES}")
        self.hsize = hsize
        self.prev_hsize = hsize.copy()
        self.trsf = np.eye(3)
        self.vel_grad = np.zeros((3, 3))
        self.prev_vel_grad = np.zeros((3, 3))
        self.next_vel_grad = None
        self.homo_deform = int(homo_deform)
        self._shift_vel_matrix = np.zeros((3, 3))
        self._image_matrix = _image_matrix(self.hsize, self._shift_vel_matrix)
        self._inverse = np.linalg.inv(hsize)
        self._shape_of = None  # the hsize array whose volume and shear are cached (:meth:`_shape`)
        if vel_grad is not None:
            self.set_vel_grad(vel_grad)

    # ------------------------------------------------------------------------------------------
    # deformation

    def set_vel_grad(self, vel_grad) -> None:
        """Assign L as YADE's ``O.cell.velGrad = L``: applied by the next Newton step."""
        vel_grad = np.array(vel_grad, dtype=float)
        if vel_grad.shape != (3, 3) or not np.all(np.isfinite(vel_grad)):
            raise ValueError(f"cell vel_grad: expected a finite (3,3) matrix, got shape {vel_grad.shape}")
        self.next_vel_grad = vel_grad

    def integrate(self, dt: float) -> None:
        """One step of the cell, (P1)-(P3): YADE's ``Cell::integrateAndUpdate(dt)``."""
        increment = dt * self.vel_grad
        self.trsf = self.trsf + increment @ self.trsf
        self.prev_hsize = self.hsize
        self._shift_vel_matrix = self.vel_grad @ self.prev_hsize
        self.hsize = self.hsize + increment @ self.hsize
        if not self._shape()[0] > 0.0:
            raise ValueError("the periodic cell degenerated (volume <= 0): the velocity gradient is too large")
        self._image_matrix = _image_matrix(self.hsize, self._shift_vel_matrix)
        self._inverse = np.linalg.inv(self.hsize)

    def _shape(self) -> tuple:
        """(det H, whether H has an off-diagonal term, the column lengths), computed once per hsize
        array: ``integrate`` makes a new array each step (an hsize changed in place would not be
        seen; nothing does that). The lengths are ``np.linalg.norm(H, axis=0)`` on Python floats:
        its ``sqrt(add.reduce(H * H, axis=0))`` adds the rows one after the other from 0
        (tests/periodic/test_compiled_cell.py compares the bits)."""
        if self._shape_of is not self.hsize:
            self._volume = float(np.linalg.det(self.hsize))
            rows = self.hsize.tolist()
            self._sheared = any(rows[a][b] != 0.0 for a in range(3) for b in range(3) if a != b)
            self._size = [math.sqrt((rows[0][j] * rows[0][j] + rows[1][j] * rows[1][j]) + rows[2][j] * rows[2][j])
                          for j in range(3)]
            self._shape_of = self.hsize
        return self._volume, self._sheared, self._size

    @property
    def volume(self) -> float:
        """det H [m^3] (YADE ``Cell.volume``)."""
        return self._shape()[0]

    @property
    def size(self) -> np.ndarray:
        """(3,) lengths of the base vectors (YADE ``Cell.size``)."""
        return np.array(self._shape()[2])

    @property
    def sheared(self) -> bool:
        """Whether H has an off-diagonal term (YADE ``Cell.hasShear``)."""
        return self._shape()[1]

    @property
    def inverse(self) -> np.ndarray:
        """(3,3) H^-1 of the current cell."""
        return self._inverse

    @property
    def spin(self) -> np.ndarray:
        """(3,) rotation rate of the cell, the axial vector of (L - L^T)/2 (YADE ``Cell.getSpin``)."""
        return axial_vector(self.vel_grad)

    # ------------------------------------------------------------------------------------------
    # images

    def image_terms(self, cell_dist: np.ndarray) -> np.ndarray:
        """(A,3) cell distances -> (A,6) the shift H c of body 2 (P4, columns 0-2) and the velocity
        L H_prev c of the shifted image (P5, columns 3-5), in one matrix product (contiguous
        operands: NumPy's BLAS product, not its slower loop over a transposed view)."""
        return cell_dist @ self._image_matrix

    def shift(self, cell_dist: np.ndarray) -> np.ndarray:
        """(A,3) cell distances -> (A,3) shifts H c of body 2 (P4)."""
        return self.image_terms(cell_dist)[:, :3]

    def shift_velocity(self, cell_dist: np.ndarray) -> np.ndarray:
        """(A,3) cell distances -> (A,3) velocities L H_prev c of the shifted image (P5)."""
        return self.image_terms(cell_dist)[:, 3:]

    def reduced(self, pos: np.ndarray) -> np.ndarray:
        """(N,3) positions -> (N,3) coordinates in the base vectors, s = H^-1 x."""
        return rows_times(self._inverse, pos)

    def nearest_image(self, separation: np.ndarray) -> np.ndarray:
        """(A,3) separations x2 - x1 -> (A,3) cell distances c minimising |x2 + H c - x1|.

        The rounded reduced separation (exact for a box), then in a sheared cell the best of its
        27 neighbours: exact for any cell whose base vectors are not sheared by more than one
        period between neighbours.
        """
        base = -np.round(rows_times(self._inverse, separation))
        if not self.sheared:  # a box: rounding each axis is the nearest image
            return base
        best = base.copy()
        best_sq = np.full(len(separation), np.inf)
        for offset in _NEIGHBOUR_OFFSETS:
            c = base + offset
            d = separation + rows_times(self.hsize, c)
            d_sq = np.einsum("ij,ij->i", d, d)
            better = d_sq < best_sq
            best[better], best_sq[better] = c[better], d_sq[better]
        return best


def rows_times(matrix: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """(3,3), (N,3) -> (N,3) the rows M v, as ``vectors @ M^T`` with M^T made contiguous: NumPy then
    calls BLAS instead of its slower loop over a transposed view."""
    return vectors @ np.ascontiguousarray(matrix.T)


def _image_matrix(hsize: np.ndarray, shift_vel_matrix: np.ndarray) -> np.ndarray:
    """(3,6) [H^T | (L H_prev)^T], contiguous: c @ it is [H c | L H_prev c] per row (P4, P5)."""
    return np.concatenate((hsize, shift_vel_matrix)).T.copy()  # copy: C order


def axial_vector(matrix: np.ndarray) -> np.ndarray:
    """(3,3) -> (3,) axial vector of the skew part W = (M - M^T)/2: (-W12, W02, -W01) (core/Cell.hpp ``getSpin``)."""
    m = matrix.tolist()  # w_ab = 0.5 (m_ab - m_ba), on Python floats: the same IEEE operations
    return np.array([-(0.5 * (m[1][2] - m[2][1])), 0.5 * (m[0][2] - m[2][0]), -(0.5 * (m[0][1] - m[1][0]))])
