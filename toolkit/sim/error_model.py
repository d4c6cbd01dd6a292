"""Why the thesis needs vision feedback (section 1.3): a cable-driven arm's tip is not where it believes.

The RAVEN's encoders sit on the motors. Between motor and joint, cables stretch under the arm's
load, and gears and capstans have backlash. The kinematic model is also calibrated only
approximately. This model turns commanded joints into true ones (what the tip really does)
and measured ones (what the robot believes):

- **offsets:** fixed, seeded calibration errors per joint;
- **cable stretch:** a smooth, seeded function of the configuration, as a gravity load would
  be;
- **backlash:** a dead band of ``backlash_deg`` on the shoulder and elbow. The joint stays
  where it is until the motor has crossed the band; from then on it lags the motor by half the
  band, on the side the motor comes from. A reversal smaller than the band does not move the
  joint at all;
- **encoder noise** on what the robot reads back.

With the defaults the tip is off by about 1 to 2 mm across the cavity. ``ErrorModel.perfect()``
gives a perfect robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ErrorModel", "CableState"]


@dataclass(frozen=True)
class ErrorModel:
    """Magnitudes of the error sources (angles in degrees, lengths in mm)."""

    seed: int = 0
    offset_deg: float = 0.9  # std of the fixed shoulder / elbow / roll calibration offsets
    insertion_offset_mm: float = 0.5  # std of the fixed insertion offset
    stretch_deg: float = 0.9  # amplitude of the configuration-dependent cable stretch
    stretch_mm: float = 0.3  # insertion cable stretch amplitude
    backlash_deg: float = 0.3  # dead-band width of shoulder and elbow
    encoder_noise_deg: float = 0.01
    encoder_noise_mm: float = 0.005

    @classmethod
    def perfect(cls) -> "ErrorModel":
        return cls(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def is_perfect(self) -> bool:
        return not any((self.offset_deg, self.insertion_offset_mm, self.stretch_deg, self.stretch_mm,
                        self.backlash_deg, self.encoder_noise_deg, self.encoder_noise_mm))

    def state(self) -> "CableState":
        """A fresh, seeded simulation state for one arm."""
        return CableState(self)


class CableState:
    """The evolving state of one arm under an :class:`ErrorModel` (backlash side, noise stream)."""

    def __init__(self, model: ErrorModel):
        self.model = model
        rng = np.random.default_rng([model.seed, 11])
        deg = np.radians
        self.offset = np.array([rng.normal(0, deg(model.offset_deg)), rng.normal(0, deg(model.offset_deg)),
                                rng.normal(0, model.insertion_offset_mm), rng.normal(0, deg(model.offset_deg)), 0.0])
        self._phase = rng.uniform(0, 2 * np.pi, (3, 2))
        self._joint = None  # where the dead band leaves each joint (before offsets and stretch)
        self._noise = np.random.default_rng([model.seed, 12])

    def stretch(self, q) -> np.ndarray:
        """Configuration-dependent stretch of the shoulder, elbow and insertion cables."""
        m = self.model
        s = np.zeros(5)
        for j, amp in ((0, np.radians(m.stretch_deg)), (1, np.radians(m.stretch_deg)), (2, m.stretch_mm)):
            p = self._phase[j]
            s[j] = amp * 0.5 * (np.sin(q[0] + p[0]) + np.sin(q[1] + p[1]))
        return s

    def true_joints(self, q_cmd) -> np.ndarray:
        """Where the joints really are when the motors are commanded to ``q_cmd``."""
        q = np.asarray(q_cmd, float)
        half = 0.5 * np.radians(self.model.backlash_deg) * np.array([1.0, 1.0, 0.0, 0.0, 0.0])
        # the dead band: the joint moves only when the motor pushes it from one side of the band
        # or the other (it starts centred: no side known yet)
        self._joint = q.copy() if self._joint is None else np.clip(self._joint, q - half, q + half)
        return self._joint + self.offset + self.stretch(q)

    def measured_joints(self, q_cmd) -> np.ndarray:
        """What the motor encoders report: the command plus encoder noise (they see no cable)."""
        m = self.model
        sigma = np.array([np.radians(m.encoder_noise_deg)] * 2 + [m.encoder_noise_mm] + [np.radians(m.encoder_noise_deg)] * 2)
        return np.asarray(q_cmd, float) + self._noise.normal(0, 1, 5) * sigma
