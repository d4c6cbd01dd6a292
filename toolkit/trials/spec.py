"""One randomized trial of the whole procedure: what ``TrialSpec.from_seed`` draws (thesis §6.2.3).

A trial's phantom holds 1 to 3 residues from the shape catalogue, placed anywhere the scan can
reach, the rim included. About half the trials are one of the thesis' hard cases:

- ``"feature-sparse"``: a residue on a washed-out patch of texture, where the reconstruction
  has few features (the thesis' trial #7);
- ``"small next to big"``: a spot beside a larger residue;
- ``"two close"``: two residues 1 to 2 mm apart;
- ``"near the rim"``: a residue reaching out to 90-95 % of the rim radius (the others stay
  within 85 %; the 7x7 scan at 4 mm sees out to the rim).

Each trial also draws wet or dry, further feature-sparse patches, the robot's error model (its
seed, and a scale of 0.5 to 1.5 on every magnitude), the webcams' sensor noise, and a slow
tissue drift. Everything comes from ``numpy.random.default_rng([seed, ...])``, so the same seed
gives the same trial on any machine and with any number of workers, and a spec is plain data:
it pickles to a worker and prints as JSON.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from ..phantom import HARD_CASES, Phantom, Placement, phantom_spec

__all__ = ["TrialSpec", "HARD_CASES", "link_faults"]

_REACH = 0.85  # residues lie within this share of the rim radius (well inside the scan's reach)
_RIM_REACH = (0.90, 0.95)  # the "near the rim" residue reaches out to this share of it


@dataclass(frozen=True)
class TrialSpec:
    """Everything one trial is made of (see the module notes). Build it with :meth:`from_seed`.

    Attributes
    ----------
    seed : int
    hard_case : str
        One of :data:`HARD_CASES`, or "" for an ordinary trial.
    phantom : dict
        The phantom's definition (``toolkit.phantom.Phantom(spec)``).
    wet : bool
    error_seed : int
    error_scale : float
        Factor on every magnitude of the default error model (1: 1 to 2 mm at the tip).
    webcam_noise_dn : float
        The webcams' sensor noise (the default sensor has 16).
    drift_mm_per_min : tuple of float
        The tissue's slow (x, y) drift.
    options : dict
        Overrides of :class:`toolkit.procedure.ProcedureOptions`.
    link : dict or None
        None: the plans are executed directly on the simulated arm. A dict: through the
        hardware cell (:class:`toolkit.bench.standin.StandIn`, registered by its own probes),
        over a link damaged by these :class:`toolkit.bench.faults.UdpFaultProxy` options
        (``{}`` for a clean link). ``from_seed(seed, through_cell=True)`` draws a fault mix
        from the seed, independently of everything else it draws (:func:`link_faults`).
    """

    seed: int
    hard_case: str = ""
    phantom: dict = field(default_factory=dict, repr=False)
    wet: bool = False
    error_seed: int = 0
    error_scale: float = 1.0
    webcam_noise_dn: float = 16.0
    drift_mm_per_min: tuple = (0.0, 0.0)
    options: dict = field(default_factory=dict)
    link: dict | None = None

    @classmethod
    def from_seed(cls, seed: int, *, through_cell: bool = False, **overrides) -> "TrialSpec":
        """The trial of ``seed``; ``overrides`` replace drawn fields (``wet=False``,
        ``options={"correct_with_sfe": False}``, ``hard_case="two close"``, ...). A new
        ``hard_case`` draws the phantom again for it. ``through_cell`` executes through the
        hardware cell over a link with the seed's fault mix (the rest of the trial unchanged)."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise TypeError(f"seed must be an int >= 0, got {seed!r}")
        if through_cell and "link" not in overrides:
            overrides["link"] = link_faults(int(seed))
        names = {f.name for f in fields(cls)} - {"seed"}
        unknown = set(overrides) - names
        if unknown:
            raise TypeError(f"from_seed got unknown override(s) {sorted(unknown)}; the fields are {sorted(names)}")
        seed = int(seed)
        rng = np.random.default_rng([seed, 15])
        hard = HARD_CASES[int(rng.integers(len(HARD_CASES)))] if rng.random() < 0.5 else ""
        hard = overrides.get("hard_case", hard)
        if hard not in HARD_CASES + ("",):
            raise ValueError(f"hard_case must be one of {HARD_CASES} or '', got {hard!r}")
        wet = bool(rng.random() < 0.3)
        error_seed = int(rng.integers(2**31))
        error_scale = round(float(rng.uniform(0.5, 1.5)), 3)
        noise = round(float(rng.uniform(10.0, 24.0)), 2)
        drift = (0.0, 0.0)
        if rng.random() < 0.3:
            speed, angle = float(rng.uniform(0.05, 0.3)), float(rng.uniform(0, 2 * np.pi))
            drift = (round(speed * np.cos(angle), 4), round(speed * np.sin(angle), 4))
        phantom = overrides.get("phantom") or _phantom(seed, hard)
        spec = cls(seed, hard, phantom, wet, error_seed, error_scale, noise, drift, {})
        return replace(spec, **{k: v for k, v in overrides.items() if k not in ("hard_case", "phantom")})

    def __post_init__(self):
        object.__setattr__(self, "drift_mm_per_min", tuple(float(v) for v in self.drift_mm_per_min))
        if self.link is not None:
            if not isinstance(self.link, dict):
                raise TypeError(f"link must be a dict of UdpFaultProxy options or None, got {type(self.link).__name__}")
            known = {"loss", "delay_s", "jitter_s", "duplicate", "reorder", "seed"}
            unknown = set(self.link) - known
            if unknown:
                raise ValueError(f"link has unknown fault option(s) {sorted(unknown)}; known: {sorted(known)}")
        from ..procedure import ProcedureOptions

        try:
            ProcedureOptions(**self.options)
        except TypeError as exc:
            raise TypeError(f"options must be ProcedureOptions fields: {exc}") from None

    # ---------------------------------------------------------------- building it

    def build_phantom(self) -> Phantom:
        return Phantom(self.phantom)

    def world(self):
        """The simulated bench of this trial."""
        from ..sim import ErrorModel, World
        from ..sim.webcam import WebcamSensor

        d = ErrorModel()
        k = self.error_scale
        model = ErrorModel(self.error_seed, d.offset_deg * k, d.insertion_offset_mm * k, d.stretch_deg * k,
                           d.stretch_mm * k, d.backlash_deg * k, d.encoder_noise_deg, d.encoder_noise_mm)
        webcam = WebcamSensor(noise_dn=self.webcam_noise_dn, seed=self.seed)
        return World(self.build_phantom(), seed=self.seed, error_model=model, wet=self.wet, webcam=webcam,
                     tissue_drift_mm_per_min=self.drift_mm_per_min)

    def procedure_options(self):
        from ..procedure import ProcedureOptions

        return ProcedureOptions(**{"tick_hz": None, **self.options})

    @property
    def shapes(self) -> tuple:
        return tuple(r["shape"] for r in self.phantom.get("residues", []))

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)


def link_faults(seed: int) -> dict:
    """The fault mix of trial ``seed`` through the cell: up to 20 % loss, 20 ms of jitter, 5 ms
    of delay, 5 % duplicates and 5 % reordering, each drawn from its own stream of the seed
    (so the trial's phantom, robot error and cameras are those of the direct trial)."""
    rng = np.random.default_rng([int(seed), 27])
    return {"loss": round(float(rng.uniform(0.0, 0.2)), 3), "jitter_s": round(float(rng.uniform(0.0, 0.02)), 4),
            "delay_s": round(float(rng.uniform(0.0, 0.005)), 4), "duplicate": round(float(rng.uniform(0.0, 0.05)), 3),
            "reorder": round(float(rng.uniform(0.0, 0.05)), 3), "seed": int(seed)}


def placement(hard: str) -> Placement:
    """Where a trial's residues go (:class:`toolkit.phantom.Placement`): within 85 % of the rim
    radius (well inside the scan's reach), 1.5 mm apart, with the trial's hard case; a washed-out
    patch somewhere on three trials in ten."""
    return Placement(reach=_REACH, gap_mm=1.5, rule="draw", hard_case=hard, rim_reach=_RIM_REACH, bland_chance=0.3,
                     stream=16, strict=False)


def _phantom(seed: int, hard: str) -> dict:
    """A phantom definition for ``seed`` and its hard case."""
    return phantom_spec(seed, placement=placement(hard), name=f"trial-{seed}",
                        description=f"TrialSpec.from_seed({seed}), hard case {hard or 'none'}")
