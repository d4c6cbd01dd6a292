"""The stereo tracker's Kalman filter (thesis eq. 5.1-5.2): a constant-velocity model of a pixel.

The state is ``x = [u, v, du, dv]`` (pixel position and its change per frame), the system
matrix ``A`` moves the position by the velocity once per frame, and ``H`` measures the
position. Process noise ``sigma_p2 * I`` and measurement noise ``sigma_m2 * I`` are the
thesis' 1e-4 and 0.1. Each frame the filter predicts, then updates with the measured marker
centroid; a frame without a measurement only predicts.
"""

from __future__ import annotations

import numpy as np

from .._validate import as_array, as_positive_float

__all__ = ["KalmanFilter"]


class KalmanFilter:
    """Linear Kalman filter of eq. 5.1 with the A and H of eq. 5.2.

    Parameters
    ----------
    dt : float
        Frame step in the model's time unit (1: velocities are per frame, as in eq. 5.2).
    sigma_p2 : float
        Process noise variance (the thesis' 0.0001).
    sigma_m2 : float
        Measurement noise variance [px^2] (the thesis' 0.1).
    initial_velocity_var : float
        Variance of the velocity when a track starts from one measurement [(px / frame)^2].

    Examples
    --------
    >>> kf = KalmanFilter()
    >>> kf.update([10.0, 20.0]).round(3).tolist()  # the first measurement starts the track
    [10.0, 20.0, 0.0, 0.0]
    >>> kf.predict().round(3).tolist()
    [10.0, 20.0, 0.0, 0.0]
    """

    def __init__(self, dt: float = 1.0, sigma_p2: float = 1e-4, sigma_m2: float = 0.1, *,
                 initial_velocity_var: float = 1.0):
        self.dt = as_positive_float(dt, "dt")
        self.sigma_p2 = as_positive_float(sigma_p2, "sigma_p2")
        self.sigma_m2 = as_positive_float(sigma_m2, "sigma_m2")
        self.initial_velocity_var = as_positive_float(initial_velocity_var, "initial_velocity_var")
        self.A = np.array([[1.0, 0.0, self.dt, 0.0], [0.0, 1.0, 0.0, self.dt], [0.0, 0.0, 1.0, 0.0],
                           [0.0, 0.0, 0.0, 1.0]])
        self.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
        self.process_cov = self.sigma_p2 * np.eye(4)
        self.measurement_cov = self.sigma_m2 * np.eye(2)
        self._x: np.ndarray | None = None
        self._P: np.ndarray | None = None

    @property
    def initialized(self) -> bool:
        return self._x is not None

    @property
    def state(self) -> np.ndarray:
        """The state estimate ``[u, v, du, dv]`` (a copy); NaN before the first measurement."""
        return np.full(4, np.nan) if self._x is None else self._x.copy()

    @property
    def position(self) -> np.ndarray:
        """The filtered pixel ``(u, v)``."""
        return self.state[:2]

    @property
    def covariance(self) -> np.ndarray:
        """The state's error covariance (4x4); NaN before the first measurement."""
        return np.full((4, 4), np.nan) if self._P is None else self._P.copy()

    def reset(self, measurement) -> np.ndarray:
        """Start the track afresh at ``measurement`` (u, v), at rest."""
        y = self._measurement(measurement)
        self._x = np.array([y[0], y[1], 0.0, 0.0])
        self._P = np.diag([self.sigma_m2, self.sigma_m2, self.initial_velocity_var, self.initial_velocity_var])
        return self.state

    def predict(self) -> np.ndarray:
        """Time update: ``x = A x``, ``P = A P A^T + sigma_p2 I``. Returns the predicted state."""
        if self._x is not None:
            self._x = self.A @ self._x
            self._P = self.A @ self._P @ self.A.T + self.process_cov
        return self.state

    def update(self, measurement) -> np.ndarray:
        """Measurement update with the measured ``(u, v)``; ``None`` keeps the prediction.

        The first measurement starts the track (:meth:`reset`). Returns the updated state.
        """
        if measurement is None:
            return self.state
        if self._x is None:
            return self.reset(measurement)
        y = self._measurement(measurement)
        S = self.H @ self._P @ self.H.T + self.measurement_cov
        K = np.linalg.solve(S, self.H @ self._P).T  # P H^T S^-1 (S and P are symmetric)
        self._x = self._x + K @ (y - self.H @ self._x)
        self._P = (np.eye(4) - K @ self.H) @ self._P
        return self.state

    @staticmethod
    def _measurement(measurement) -> np.ndarray:
        y = as_array(measurement, "measurement").reshape(-1)
        if y.shape != (2,) or not np.all(np.isfinite(y)):
            raise ValueError(f"measurement must be a finite (u, v) pixel, got {measurement!r}")
        return y
