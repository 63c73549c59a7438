"""The mapper's filter back ends: one joint EKF (SLAM), and independent landmark filters.

- :class:`JointFilter`: the robots' poses and the confirmed landmarks in one state, on
  filterpy 2.0's ``ExtendedKalmanFilter``. Each robot has a pose block (3 rows), each
  landmark a block of 2. The state is held at a capacity that doubles when full, its unused
  rows zero in x and P (so no update touches them), and only filterpy's public attributes are
  set. A move touches only its robot's rows, O(n); an update is filterpy's own for small
  states and, beyond ``dense_max``, the same Joseph-form update factored in O(n^2)
  (:func:`factored_update`).
- :class:`LandmarkFilters`: landmarks each with its own 2 x 2 filter, the pose taken as
  given with its covariance added to the sighting's (known-poses mapping, and SLAM's
  tentative landmarks before they join the joint state). Stored as arrays; the update is
  filterpy's EKF update (Joseph form) written out for 2 x 2, for several landmarks at once.

Both are checked against filterpy's ``update`` in the tests.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from irmap_robot.geometry import compose, compose_jacobians, wrap

__all__ = ["JointFilter", "LandmarkFilters", "factored_update", "angle_residual"]


def angle_residual(a, b):
    """z - h(x) for (range, angle) column vectors, the angle wrapped."""
    d = a - b
    d[1, 0] = wrap(d[1, 0])
    return d


def factored_update(x: np.ndarray, P: np.ndarray, z, hs, hx, r, idx):
    """filterpy's EKF update (Joseph form) for an H whose only non-zero columns are ``idx``
    (hs: those columns, (2, len(idx))), in O(n^2): with PHt = P H^T, S = H P H^T + R,
    K = PHt S^-1,

        (I - KH) P (I - KH)^T + K R K^T = P - K PHt^T - PHt K^T + K S K^T = P - K PHt^T,

    one rank-2 change of P. Writes x (n, 1) and P (n, n) in place (views may be passed); returns
    (y, S, SI, K)."""
    pht = P[:, idx] @ hs.T                                # (n, 2)
    S = hs @ pht[idx] + r
    SI = np.linalg.inv(S)
    K = pht @ SI
    y = angle_residual(z, hx)
    x += K @ y
    P -= K @ pht.T                 # K S K^T = K PHt^T: the Joseph form's terms, summed
    return y, S, SI, K


_I2 = np.eye(2)


class JointFilter:
    """Robots' poses and landmarks in one EKF. Blocks are addressed by their first row."""

    def __init__(self, capacity: int = 32, dense_max: int = 63):
        self.n = 0                        # rows in use
        self.dense_max = int(dense_max)   # filterpy's dense O(n^3) update up to this many rows
        self.ekf = self._new(max(int(capacity), 8))

    @staticmethod
    def _new(dim: int) -> ExtendedKalmanFilter:
        f = ExtendedKalmanFilter(dim_x=dim, dim_z=2)
        f.x = np.zeros((dim, 1))
        f.P = np.zeros((dim, dim))
        f.Q = np.zeros((dim, dim))
        return f

    @property
    def x(self) -> np.ndarray:
        return self.ekf.x[:self.n, 0]

    @property
    def P(self) -> np.ndarray:
        return self.ekf.P[:self.n, :self.n]

    def _grow(self, k: int) -> None:
        cap = self.ekf.x.shape[0]
        if self.n + k <= cap:
            return
        while cap < self.n + k:
            cap *= 2
        f = self._new(cap)
        f.x[:self.n] = self.ekf.x[:self.n]
        f.P[:self.n, :self.n] = self.ekf.P[:self.n, :self.n]
        self.ekf = f

    def add_pose(self, pose, covariance) -> int:
        """A robot's pose block, uncorrelated with the rest; returns its first row."""
        self._grow(3)
        s = self.n
        self.ekf.x[s:s + 3, 0] = pose
        self.ekf.P[s:s + 3, s:s + 3] = covariance
        self.n += 3
        return s

    def add_landmark(self, mean, covariance, cross) -> int:
        """A landmark block with its (2, 2) covariance and (2, n) cross-covariance with the
        state; returns its first row."""
        self._grow(2)
        s, P = self.n, self.ekf.P
        self.ekf.x[s:s + 2, 0] = mean
        P[s:s + 2, :s] = cross
        P[:s, s:s + 2] = np.asarray(cross).T
        P[s:s + 2, s:s + 2] = covariance
        self.n += 2
        return s

    def clone(self, row: int) -> int:
        """A copy of the pose block at ``row``, as a block of its own: the same pose at this
        moment, fully correlated with it, that later moves leave where it is (stochastic
        cloning). Returns its first row."""
        self._grow(3)
        s, x, P = self.n, self.ekf.x, self.ekf.P
        p = slice(row, row + 3)
        x[s:s + 3] = x[p]
        P[s:s + 3, :s] = P[p, :s]
        P[:s, s:s + 3] = P[:s, p]
        P[s:s + 3, s:s + 3] = P[p, p]
        self.n += 3
        return s

    def remove(self, row: int, k: int) -> None:
        """Drop the block of k rows at ``row`` (marginalise it out: a Gaussian's marginal is its
        other rows); the rows after it move up by k."""
        n, x, P = self.n, self.ekf.x, self.ekf.P
        keep = np.r_[0:row, row + k:n]
        x[:n - k] = x[keep]
        P[:n - k, :n - k] = P[np.ix_(keep, keep)]
        x[n - k:n] = 0.0
        P[n - k:n, :n] = 0.0
        P[:n, n - k:n] = 0.0
        self.n -= k

    def block(self, s: int, k: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """Mean (k,) and covariance (k, k) of the block at row s (copies)."""
        return self.ekf.x[s:s + k, 0].copy(), self.ekf.P[s:s + k, s:s + k].copy()

    def move(self, pose_row: int, u, u_covariance) -> None:
        """Move a robot by u (its frame) with covariance (3, 3): x' = pose (+) u, and
        P' = F P F^T + Fu Q Fu^T with F the identity but for the pose block: only the pose's
        rows and columns change."""
        p = slice(pose_row, pose_row + 3)
        x, P, n = self.ekf.x, self.ekf.P, self.n
        pose = x[p, 0].copy()
        fx, fu = compose_jacobians(pose, u)
        x[p, 0] = compose(pose, u)
        rows = fx @ P[p, :n]
        P[p, :n] = rows
        P[:n, p] = rows.T
        P[p, p] = rows[:, p] @ fx.T + fu @ np.asarray(u_covariance, dtype=float) @ fu.T

    def innovation_covariances(self, pose_row: int, slots: np.ndarray, hx: np.ndarray, hl: np.ndarray) -> np.ndarray:
        """H P H^T (k, 2, 2) for landmarks at rows ``slots`` (k,) seen from the robot at
        ``pose_row``, with Jacobians hx (k, 2, 3) and hl (k, 2, 2)."""
        P = self.ekf.P
        two, three = np.arange(2), np.arange(3) + pose_row
        pll = P[slots[:, None, None] + two[None, :, None], slots[:, None, None] + two[None, None, :]]
        ppl = P[three[None, :, None], slots[:, None, None] + two[None, None, :]]            # (k, 3, 2)
        cross = hx @ ppl @ hl.transpose(0, 2, 1)
        pp = P[pose_row:pose_row + 3, pose_row:pose_row + 3]
        return hx @ pp @ hx.transpose(0, 2, 1) + cross + cross.transpose(0, 2, 1) + hl @ pll @ hl.transpose(0, 2, 1)

    def update(self, pose_row: int, slot: int, z: np.ndarray, predict, angle: int | None, r: np.ndarray) -> None:
        """Correct with one sighting z (2,) of the landmark at row ``slot`` from the robot at
        ``pose_row``; ``predict(pose, mean) -> (h (2,), hx (2, 3), hl (2, 2))``; ``angle``:
        the landmark's angle index to wrap afterwards (or None)."""
        f, n = self.ekf, self.n
        p, s = pose_row, slot
        if n <= self.dense_max:
            dim = f.x.shape[0]

            def jac(x):
                _, hx, hl = predict(x[p:p + 3, 0], x[s:s + 2, 0])
                h = np.zeros((2, dim))
                h[:, p:p + 3], h[:, s:s + 2] = hx, hl
                return h

            def hfun(x):
                return predict(x[p:p + 3, 0], x[s:s + 2, 0])[0].reshape(2, 1)

            f.update(z.reshape(2, 1), jac, hfun, R=r, residual=angle_residual)
        else:
            h, hx, hl = predict(f.x[p:p + 3, 0], f.x[s:s + 2, 0])
            idx = np.r_[p:p + 3, s:s + 2]
            factored_update(f.x[:n], f.P[:n, :n], z.reshape(2, 1), np.hstack([hx, hl]), h.reshape(2, 1), r, idx)
        f.x[p + 2, 0] = wrap(f.x[p + 2, 0])
        if angle is not None:
            f.x[s + angle, 0] = wrap(f.x[s + angle, 0])


    def update_pose(self, pose_row: int, z: np.ndarray, h: np.ndarray, hx: np.ndarray, r: np.ndarray) -> None:
        """Correct with a sighting z (2,) of a landmark that is not in the state (a saved
        map's, held fixed): prediction h (2,), dz/dpose hx (2, 3), and r the sighting's
        covariance with the landmark's own uncertainty added (dz/dmean C dz/dmean^T)."""
        n, p = self.n, pose_row
        factored_update(self.ekf.x[:n], self.ekf.P[:n, :n], z.reshape(2, 1), hx, h.reshape(2, 1), r,
                        np.arange(p, p + 3))
        self.ekf.x[p + 2, 0] = wrap(self.ekf.x[p + 2, 0])

    def set_pose(self, pose_row: int, pose, covariance) -> None:
        """Put a pose block at ``pose`` with ``covariance``, uncorrelated with the rest (a
        robot relocalised: what the state said of its pose is dropped)."""
        p = slice(pose_row, pose_row + 3)
        self.ekf.x[p, 0] = pose
        self.ekf.P[p, :] = 0.0
        self.ekf.P[:, p] = 0.0
        self.ekf.P[p, p] = covariance


class LandmarkFilters:
    """Independent 2 x 2 landmark filters, addressed by slot; freed slots are reused."""

    def __init__(self, capacity: int = 64):
        self.mean = np.zeros((capacity, 2))
        self.cov = np.zeros((capacity, 2, 2))
        self._free: list[int] = []
        self._n = 0

    def add(self, mean, covariance) -> int:
        if self._free:
            k = self._free.pop()
        else:
            if self._n == len(self.mean):
                self.mean = np.concatenate([self.mean, np.zeros_like(self.mean)])
                self.cov = np.concatenate([self.cov, np.zeros_like(self.cov)])
            k = self._n
            self._n += 1
        self.mean[k] = mean
        self.cov[k] = covariance
        return k

    def remove(self, slot: int) -> None:
        self.mean[slot] = 0.0
        self.cov[slot] = 0.0
        self._free.append(slot)

    def block(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        return self.mean[slot].copy(), self.cov[slot].copy()

    def update(self, slots: np.ndarray, nu: np.ndarray, hl: np.ndarray, r: np.ndarray,
               angles: np.ndarray) -> None:
        """Correct landmarks ``slots`` (k,) (distinct) at once: innovations nu (k, 2) (z - h,
        angle wrapped), Jacobians hl (k, 2, 2), sighting covariances r (k, 2, 2) (the pose's
        share included); ``angles`` (k,) the index of each state's angle to wrap, -1 for none.
        The Joseph form of filterpy's update: P' = (I - KH) P (I - KH)^T + K R K^T."""
        P = self.cov[slots]
        pht = P @ hl.transpose(0, 2, 1)
        S = hl @ pht + r
        si = np.empty_like(S)                                 # S^-1, 2 x 2 in closed form
        det = S[:, 0, 0] * S[:, 1, 1] - S[:, 0, 1] * S[:, 1, 0]
        si[:, 0, 0], si[:, 1, 1] = S[:, 1, 1] / det, S[:, 0, 0] / det
        si[:, 0, 1], si[:, 1, 0] = -S[:, 0, 1] / det, -S[:, 1, 0] / det
        K = pht @ si
        self.mean[slots] += (K @ nu[:, :, None])[:, :, 0]
        ikh = _I2 - K @ hl
        P = ikh @ P @ ikh.transpose(0, 2, 1) + K @ r @ K.transpose(0, 2, 1)
        self.cov[slots] = 0.5 * (P + P.transpose(0, 2, 1))
        turned = angles >= 0
        if turned.any():
            at = (slots[turned], angles[turned])
            self.mean[at] = wrap(self.mean[at])
