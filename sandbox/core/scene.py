"""Scenes as data: TOML files validated completely at load into frozen dataclasses.

A scene file sets only what differs from the defaults below; every field is SI (the unit is
in its name) or dimensionless. ``load_scene(name_or_path, overrides)`` reads a file,
``scene_from_dict(table, overrides=...)`` takes the same table built in code; both apply the
dotted-path overrides (``{"intruder.density_ratio": 0.2}``), validate every field and the
relations between them, and return a :class:`Scene`. Any problem raises
:class:`~sandbox.core.errors.InputError` with one line: the file, the dotted field, the value and
what is allowed. The bed's geometry the relations check lives in :mod:`sandbox.core.geometry`.

Example scene (``scenes/smoke.toml``)::

    description = "Tiny bed for tests"
    duration_s = 3.0
    [beads]
    count = 120
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from . import drive as _drive
from .errors import InputError, invalid
from .geometry import (
    MASS_RATIO_VALIDATED,
    MAX_FILL_FRACTION,
    RANDOM_CLOSE_PACKING_2D,
    density_ratio_range,
    lattice_rows,
    max_bead_radius,
    mean_bead_area,
    predicted_bed_height,
    predicted_mass_ratio,
)


# --------------------------------------------------------------------------- field checks
@dataclass(frozen=True)
class Check:
    """What a field accepts. ``kind`` is float, int, str, bool or range (``[low, high]``, two finite numbers,
    low <= high); bounds are inclusive unless open."""

    kind: str
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple[str, ...] | None = None
    optional: bool = False  # None (absent) allowed
    words: tuple[str, ...] = ()  # strings a numeric field accepts as they are (start_depth's "paper")

    def allowed(self) -> str:
        if self.choices:
            return "one of " + ", ".join(self.choices)
        noun = {"float": "a finite number", "int": "an integer", "str": "a string", "bool": "true or false",
                "range": "[low, high], two finite numbers with low <= high"}[self.kind]
        bounds = []
        if self.gt is not None:
            bounds.append(f"> {self.gt:g}")
        if self.ge is not None:
            bounds.append(f">= {self.ge:g}")
        if self.lt is not None:
            bounds.append(f"< {self.lt:g}")
        if self.le is not None:
            bounds.append(f"<= {self.le:g}")
        words = "".join(f', or "{word}"' for word in self.words)
        return noun + (" " + " and ".join(bounds) if bounds else "") + words

    def coerce(self, value: Any) -> Any:
        """Return the validated value or raise ``ValueError`` (message filled in by the caller)."""
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ValueError
            return value
        if self.kind == "str":
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise ValueError
            return value
        if self.kind == "range":
            if not isinstance(value, (list, tuple)) or len(value) != 2:
                raise ValueError
            low, high = (Check("float").coerce(v) for v in value)
            if not low <= high:
                raise ValueError
            return (low, high)
        if isinstance(value, str) and value in self.words:
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError
        if self.kind == "int":
            if isinstance(value, float):
                raise ValueError
            number: float = int(value)
        else:
            number = float(value)
            if not math.isfinite(number):
                raise ValueError
        if self.gt is not None and not number > self.gt:
            raise ValueError
        if self.ge is not None and not number >= self.ge:
            raise ValueError
        if self.lt is not None and not number < self.lt:
            raise ValueError
        if self.le is not None and not number <= self.le:
            raise ValueError
        return number


def param(default, check: Check, doc: str):
    """A scene field: its default, what it accepts and a one-line description (shown in docs/manual.md)."""
    return field(default=default, metadata={"check": check, "doc": doc})


POSITIVE = Check("float", gt=0)
# intruder.start_depth = "paper": the paper's Fig. 1-2 start a light intruder at the top and a heavy one at the
# bottom. In the shipped 11.6 cm bed a heavy one starts its radius off the floor; a light one with its top 2 cm
# under the surface, below the loose layer the bed throws up each cycle (started with its top 1 cm under, at 0.2,
# it floated up with that layer in one of four seeds: docs/results/profile/)
PAPER_START_DEPTH = {"light": 0.3, "heavy": 0.85}
NONNEGATIVE = Check("float", ge=0)
FRACTION = Check("float", ge=0, le=1)
COEFFICIENT = Check("float", ge=0, le=1)


# --------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class Box:
    """The container. Its inner floor is at y = 0, its inner walls at x = 0 and x = width."""

    width_m: float = param(0.15, POSITIVE, "inner width")
    height_m: float = param(0.30, POSITIVE, "inner height (a lid closes the box)")
    depth_m: float = param(0.005, POSITIVE, "thickness of the disc layer; turns areas into volumes and masses")
    wall_thickness_m: float = param(0.02, POSITIVE, "wall thickness: 8 bead radii, so a disc crushed into a wall at Γ = 20 is pushed back, not through")
    friction: float = param(0.5, NONNEGATIVE, "Coulomb friction of the walls")
    elasticity: float = param(0.5, COEFFICIENT, "restitution of the walls")
    front_back_friction: float = param(0.0, Check("float", ge=0, le=2),
                                       "μ_w·K of the real cell's front and back walls (their friction coefficient "
                                       "times Janssen's pressure ratio); 0: a pure 2D bed. See How the simulation is set up")
    cell_thickness_m: float = param(0.027, POSITIVE,
                                    "the real cell's thickness between those walls (the paper's 2.7 cm); "
                                    "with front_back_friction, sets the friction's strength (screening length D/(2μ_w·K))")
    front_back_static: bool = param(False, Check("bool"),
                                    "the walls also hold a body at rest against its apparent weight, up to the Coulomb "
                                    "limit (friction against the slide the step is about to start; false: kinetic only)")
    front_back_load: str = param("contacts", Check("str", choices=("contacts", "vertical", "stress")),
                                 "what the walls press on a body with: contacts (its in-plane contact load Σ‖f‖, the "
                                 "mean stress), vertical (Σ 2 f n_y², the vertical stress, as Janssen's walls) or "
                                 "stress (vertical, averaged over the 3 × 3 cells of two bead diameters around it: the "
                                 "packing's local stress, not the force chain a bead happens to sit in)")
    front_back_janssen: str = param("none", Check("str", choices=("none", "scaled", "cap")),
                                    "how that load saturates with depth z below the surface: none, scaled (times "
                                    "Janssen's λ(1 − e^(−z/λ))/z) or cap (at most a Janssen column's load at z under "
                                    "the apparent gravity: the rigid contacts stop a landing bed within a step, where "
                                    "the real, compliant one shares the deceleration with its walls)")


@dataclass(frozen=True)
class Beads:
    """The bed of small discs, built from the seed and settled before shaking starts."""

    count: int = param(700, Check("int", ge=1), "number of discs")
    radius_m: float = param(0.0025, POSITIVE, "mean disc radius")
    radius_spread: float = param(0.1, Check("float", ge=0, lt=0.5),
                                 "radii uniform in radius·(1 ± spread): polydispersity stops a 2D bed crystallising")
    density_kg_m3: float = param(2500.0, POSITIVE, "material density of a disc (glass)")
    friction: float = param(0.5, NONNEGATIVE, "Coulomb friction")
    elasticity: float = param(0.5, COEFFICIENT, "restitution")


@dataclass(frozen=True)
class Intruder:
    """The large disc whose rise or sink is measured."""

    radius_m: float = param(0.0125, POSITIVE, "radius")
    density_ratio: float = param(5.0, Check("float", gt=0, le=1e4),
                                 "ρi/ρm: intruder density over the settled bed's bulk density")
    start_depth: float | str = param(0.6, Check("float", ge=0, le=1, words=("paper",)),
                                     "depth of its centre below the surface, as a fraction of the bed height; \"paper\": "
                                     "where the paper's intruders start, a light one (ρi/ρm < 1) just under the surface "
                                     f"({PAPER_START_DEPTH['light']:g}), any other at the bottom "
                                     f"({PAPER_START_DEPTH['heavy']:g})")

    def start_depth_fraction(self) -> float:
        """:attr:`start_depth` as a number (``"paper"`` resolved by the density ratio)."""
        if self.start_depth == "paper":
            return PAPER_START_DEPTH["light" if self.density_ratio < 1 else "heavy"]
        return float(self.start_depth)
    friction: float = param(0.5, NONNEGATIVE, "Coulomb friction")
    elasticity: float = param(0.5, COEFFICIENT, "restitution")


@dataclass(frozen=True)
class Shaking:
    """The vertical drive. Give ``gamma`` or ``amplitude_m``; the other follows (Γ = Aω²/g for a sine)."""

    waveform: str = param("sine", Check("str", choices=_drive.WAVEFORMS), "sine, or tap (brief shocks)")
    frequency_hz: float = param(11.7, POSITIVE, "drive frequency (taps per second for tap)")
    gamma: float | None = param(None, Check("float", gt=0, le=100, optional=True),
                                "peak box acceleration over g (default 4.7 when amplitude_m is not given)")
    amplitude_m: float | None = param(None, Check("float", gt=0, optional=True), "peak box displacement")
    tap_duration_s: float = param(0.02, POSITIVE, "duration of one tap pulse (tap only)")


@dataclass(frozen=True)
class Solver:
    """Integration and contact settings. Contact lengths are scaled by the mean bead radius."""

    dt_s: float = param(0.0005, POSITIVE, "time step")
    iterations: int = param(10, Check("int", ge=1, le=1000), "contact solver iterations per step")
    frame: str = param("container", Check("str", choices=("container", "lab")),
                       "container: static box, apparent gravity g(Γcosωt − 1); lab: box moves, gravity −g")
    slop_ratio: float = param(0.01, Check("float", ge=0, le=0.5),
                              "allowed overlap before correction, over the bead radius (pymunk's 0.1 is for pixels)")
    overlap_correction: float = param(0.2, Check("float", gt=0, le=1),
                                      "fraction of an overlap removed per step (sets pymunk's collision_bias)")
    collision_persistence: int = param(3, Check("int", ge=1, le=100), "steps a separated contact is remembered")
    broadphase: str = param("auto", Check("str", choices=("auto", "hash", "tree")),
                            "hash: pymunk's spatial hash (4-9x faster for many near-equal discs); tree: its default "
                            "bounding-box tree; auto: hash from 64 beads up")
    hash_cell_diameters: float = param(2.0, Check("float", gt=0, le=100), "spatial hash cell size in bead diameters")
    max_travel_ratio: float = param(0.25, Check("float", ge=0, le=10),
                                    "substep so that the drive's peak speed moves a disc at most this many bead "
                                    "radii per physics step (0: never substep); the summary reports the substeps")


@dataclass(frozen=True)
class Tracker:
    """Stroboscopic measurement of the intruder's height and the velocity fit."""

    strobe_phase_rad: float = param(math.pi, Check("float", ge=0, lt=2 * math.pi),
                                    "drive phase of the once-per-cycle sample (π: box at its lowest, bed pressed down)")
    reference: str = param("floor", Check("str", choices=("floor", "bed_base")),
                           "heights for the fit: floor (container frame, as the paper) or bed_base (above the "
                           "bed's underside: removes the bed's flights from the noise)")
    margin_m: float = param(0.005, NONNEGATIVE,
                            "the fit uses samples whose intruder stays this far from floor and surface (until it first does not, "
                            "once min_samples are in)")
    exit_cycles: int = param(3, Check("int", ge=1),
                             "stop once the intruder has been at the surface or floor for this many cycles")
    min_samples: int = param(6, Check("int", ge=3), "fewest in-window samples for a velocity")
    stop_rel_ci95: float = param(0.0, NONNEGATIVE,
                                 "stop once the 95 % CI is below this fraction of the fitted speed (0: never stop on precision)")


@dataclass(frozen=True)
class Guards:
    """Run-time checks at every strobe; a tripped guard stops the run with exit code 3."""

    max_overlap_ratio: float = param(0.7, Check("float", gt=0),
                                     "deepest allowed contact penetration over the bead radius")
    max_speed_factor: float = param(20.0, Check("float", gt=0),
                                    "fastest allowed disc speed relative to the box, over the drive's speed scale")
    max_energy_factor: float = param(25.0, Check("float", gt=0),
                                     "largest allowed mean kinetic energy per unit mass relative to the box, "
                                     "over half the squared speed scale")
    escape_tolerance_ratio: float = param(0.5, NONNEGATIVE,
                                          "a disc centre this many bead radii outside the box counts as escaped")


@dataclass(frozen=True)
class Model:
    """The paper's reverse-buoyancy model, evaluated for the scene's drive."""

    nu0_per_s: float = param(840.0, POSITIVE, "drag constant ν0 (the paper's fit: 840 s⁻¹)")


@dataclass(frozen=True)
class Gas:
    """Interstitial gas in the bed's pores (see sandbox/gas.py for the equations)."""

    model: str = param("none", Check("str", choices=("none", "held", "darcy", "field")),
                       "none: vacuum; held: low-permeability limit (the gas holds the bed while g_eff > 0); "
                       "darcy: finite permeability, Darcy flow as the bed moves against the base (one "
                       "force for the whole bed); field: the pressure resolved on a grid (sandbox/gas_field.py)")
    viscosity_pa_s: float = param(1.8e-5, POSITIVE, "gas viscosity μ (air at 20 °C)")
    grain_diameter_m: float = param(230e-6, POSITIVE,
                                    "grain size of the real bed the discs stand for (Carman–Kozeny permeability)")
    porosity: float = param(0.4, Check("float", gt=0, lt=1), "porosity of the real bed (Carman–Kozeny permeability)")
    permeability_m2: float | None = param(None, Check("float", gt=0, optional=True),
                                          "bed permeability k; when set, replaces the Carman–Kozeny value "
                                          "(field: the value at the settled packing)")
    pressure_pa: float = param(101325.0, POSITIVE, "ambient pressure P0 (field: sets the gas's compressibility)")
    compressible: bool = param(True, Check("bool"),
                               "field: keep the gas's storage term ε/P0 ∂p/∂t (false: the incompressible limit)")
    cell_bead_diameters: float = param(2.0, Check("float", ge=0.5, le=20),
                                       "field: grid cell size in mean bead diameters")
    headroom_m: float = param(0.05, POSITIVE, "field: the grid reaches this far above the settled bed (p = 0 there)")
    intruder_shape: str = param("disc", Check("str", choices=("disc", "sphere")),
                                "field: the gas force on the impermeable intruder, 2 V(−∇p) and the Darcy drag V μ U/k "
                                "of a disc (2D), or 1.5 V(−∇p) and V μ U/(2k) of a sphere (3D)")
    update_interval: int = param(1, Check("int", ge=1, le=100),
                                 "field: solve the pressure every this many physics steps (with that step), the last "
                                 "solve's forces applied in between; the paper's bed equilibrates its pressure in "
                                 "~7 ms, 14 steps of 0.5 ms (1: every step)")


@dataclass(frozen=True)
class Expect:
    """What ``sandbox check`` / ``sb.check`` expects of the scene: not physics, so not in its content hash."""

    direction: str | None = param(None, Check("str", choices=("rise", "sink", "still"), optional=True),
                                  "the measured direction: rise, sink or still")
    velocity_mm_s: tuple[float, float] | None = param(None, Check("range", optional=True),
                                                      "the measured velocity lies in [low, high] (mm/s)")
    within_model_factor: float | None = param(None, Check("float", ge=1, optional=True),
                                              "the measured velocity within ×k of the model's (same sign, "
                                              "at most k times larger or smaller)")
    precision: float | None = param(None, Check("float", gt=0, le=1, optional=True),
                                    "measure to this relative 95 % half-width (absent: `sandbox measure`'s 0.1)")
    # ge = sandbox.studies.measure.MIN_SEEDS (a test keeps them equal; core does not import studies)
    max_seeds: int | None = param(None, Check("int", ge=3, optional=True),
                                  "give up measuring after this many seeds (absent: `sandbox measure`'s 100)")

    CRITERIA = ("direction", "velocity_mm_s", "within_model_factor")  # what can pass or fail

    def given(self) -> dict[str, Any]:
        """The fields the scene set (its ``[expect]`` table, resolved)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if getattr(self, f.name) is not None}


SECTIONS: dict[str, type] = {
    "box": Box, "beads": Beads, "intruder": Intruder, "shaking": Shaking, "solver": Solver,
    "tracker": Tracker, "guards": Guards, "model": Model, "gas": Gas,
}
# Sections that are not physics: validated like the others, kept out of to_dict() and content_hash
# (results folders resume by the hash, and an expectation changes no run).
EXTRA_SECTIONS: dict[str, type] = {"expect": Expect}
ALL_SECTIONS: dict[str, type] = {**SECTIONS, **EXTRA_SECTIONS}
TOP_LEVEL: dict[str, Check] = {
    "description": Check("str"),
    "seed": Check("int", ge=0),
    "duration_s": POSITIVE,
    "settle_s": NONNEGATIVE,
}
TOP_DEFAULTS = {"description": "", "seed": 0, "duration_s": 30.0, "settle_s": 1.0}
TOP_DOCS = {
    "description": "one line shown by `sandbox list`",
    "seed": "seeds the bed's construction (radii and placement)",
    "duration_s": "longest shaking time; the run stops earlier once the answer is known",
    "settle_s": "settling time under plain gravity before shaking",
}


_SEED_MARK = -918273645  # a value no valid seed takes: where the seed goes in the hashed text


@dataclass(frozen=True)
class Scene:
    """A complete, validated scene. Build with :func:`load_scene` or :func:`scene_from_dict`."""

    name: str
    source: str
    description: str
    seed: int
    duration_s: float
    settle_s: float
    box: Box
    beads: Beads
    intruder: Intruder
    shaking: Shaking
    solver: Solver
    tracker: Tracker
    guards: Guards
    model: Model
    gas: Gas
    expect: Expect = field(default_factory=Expect)  # for `sandbox check`; not physics, not in content_hash
    # What the scene was built from (the table as given, and the overrides applied to it), so a sweep can
    # rebuild it with more overrides in a worker that has no scene file. Not part of its physics or equality.
    table: dict = field(default_factory=dict, compare=False, repr=False)
    overrides: dict = field(default_factory=dict, compare=False, repr=False)

    def to_dict(self) -> dict:
        """Every physical field (not name/source): what :attr:`content_hash` covers."""
        out = {k: getattr(self, k) for k in TOP_LEVEL if k != "description"}
        for section in SECTIONS:
            out[section] = dataclasses.asdict(getattr(self, section))
        return out

    @property
    def content_hash(self) -> str:
        """SHA-256 (first 16 hex digits) of the resolved fields: equal hashes, equal physics."""
        return self.seed_hashes([self.seed])[0]

    def seed_hashes(self, seeds) -> list[str]:
        """The :attr:`content_hash` of this scene at each of ``seeds``, without building a scene per seed.

        A sweep identifies each run by it (its resolved physics, not how its fields were spelled), and
        plans 100 000 seeds in a moment this way.
        """
        fields = self.hashed_fields()
        fields["seed"] = _SEED_MARK
        head, tail = json.dumps(fields, sort_keys=True, separators=(",", ":")).split(f'"seed":{_SEED_MARK}')
        return [hashlib.sha256(f'{head}"seed":{int(seed)}{tail}'.encode()).hexdigest()[:16] for seed in seeds]

    def hashed_fields(self) -> dict:
        """What :attr:`content_hash` covers: :meth:`to_dict` without the options that change nothing at their
        defaults (so results made before those options existed keep their hashes, and their folders resume)."""
        fields = self.to_dict()
        # the physics, not its spelling: "paper" hashes as the depth it resolves to
        fields["intruder"]["start_depth"] = self.intruder.start_depth_fraction()
        box = fields["box"]
        if not box["front_back_friction"]:  # off, the cell's thickness changes nothing: hashes of
            for key in ("front_back_friction", "cell_thickness_m"):  # results made before these fields stay valid
                del box[key]
        # the wall model's options, at their defaults (or with the walls off), leave earlier results' hashes valid
        for key, default in (("front_back_static", False), ("front_back_load", "contacts"),
                             ("front_back_janssen", "none")):
            if box[key] == default or "front_back_friction" not in box:
                del box[key]
        if fields["gas"]["update_interval"] == 1:  # every step, as before the field had the option
            del fields["gas"]["update_interval"]
        return fields

    def drive(self) -> _drive.Drive:
        s = self.shaking
        amplitude = cast(float, s.amplitude_m)  # resolved at load: never None in a Scene
        return _drive.Drive(s.waveform, s.frequency_hz, amplitude, s.tap_duration_s)

    def with_overrides(self, overrides: dict[str, Any]) -> Scene:
        """A new scene with dotted-path overrides applied and validated like the file."""
        raw = self.to_dict()
        raw["description"] = self.description
        if self.expect.given():
            raw["expect"] = self.expect.given()
        # Resolved gamma and amplitude are both present; keep gamma (an amplitude override drops it).
        raw["shaking"].pop("amplitude_m")
        return scene_from_dict(raw, source=self.source, name=self.name, overrides=overrides)


# --------------------------------------------------------------------------- loading
def scene_dir() -> Path:
    """Directory of the shipped scenes (installed inside the package as sandbox/scenes)."""
    package = Path(__file__).resolve().parent.parent  # sandbox/, this file is sandbox/core/scene.py
    for candidate in (package / "scenes", package.parent / "scenes"):
        if candidate.is_dir() and any(candidate.glob("*.toml")):
            return candidate
    return package.parent / "scenes"


def shipped_scenes() -> dict[str, Path]:
    return {p.stem: p for p in sorted(scene_dir().glob("*.toml"))}


def describe_scenes() -> list[str]:
    """One line per shipped scene: name and description."""
    lines = []
    width = max((len(name) for name in shipped_scenes()), default=0) + 2
    for name, path in shipped_scenes().items():
        try:
            text = tomllib.loads(path.read_text(encoding="utf-8")).get("description", "")
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
            text = "(unreadable)"
        lines.append(f"{name:<{width}}{text}")
    return lines


SCENE_LIMIT_BYTES = 1_000_000  # a scene sets a few dozen fields: a bigger "scene" is something else
SCENE_ALLOWED = "a UTF-8 TOML scene file"


def resolve_scene_path(name_or_path: str) -> Path:
    """A path to an existing file, or a shipped scene's name; anything else is an InputError saying what it is."""
    from .inputs import what_it_is

    path = Path(name_or_path)
    if path.suffix == ".toml" or os.path.lexists(path) or "/" in name_or_path:
        kind = what_it_is(path)
        if kind == "missing":
            raise InputError(f"{name_or_path}: no such scene file")
        if kind is not None:
            raise InputError(f"{name_or_path}: {kind}, not a scene file; allowed: {SCENE_ALLOWED}")
        return path
    scenes = shipped_scenes()
    if name_or_path not in scenes:
        raise InputError(f"{name_or_path}: unknown scene; shipped scenes: {', '.join(scenes) or '(none)'}")
    return scenes[name_or_path]


def parse_value(text: str) -> Any:
    """A field value written as text (an override typed by a user): TOML, or a bare word as a string.

    ``'300'`` → 300, ``'0.2'`` → 0.2, ``'"tap"'`` and ``'tap'`` → ``'tap'``, ``'nan'`` → nan (refused later
    by the field's check, with the field's own message).
    """
    text = text.strip()
    if text.lower() in ("nan", "+nan", "-nan", "inf", "+inf", "-inf"):
        return float(text)
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word such as `tap` or `lab`
    except RecursionError:
        value = None
    if value is None or _too_deep(value) is not None:
        raise InputError(f"{text}: nested more than {MAX_NESTING} levels deep; allowed: a number, a string, true or "
                         "false, or [low, high]")
    return value


MAX_NESTING = 8  # a valid scene nests 3 deep (section, field, a [low, high] pair); a deeper one is refused unread


def _too_deep(value: Any) -> str | None:
    """Where ``value`` nests deeper than ``MAX_NESTING`` levels (a dotted path), or None; without recursion, so a
    5000-deep table is told, not a RecursionError."""
    stack = [(value, "", 0)]
    while stack:
        item, where, depth = stack.pop()
        if depth > MAX_NESTING:
            return where
        if isinstance(item, Mapping):
            stack.extend((v, f"{where}.{k}" if where else str(k), depth + 1) for k, v in item.items())
        elif isinstance(item, (list, tuple)):
            stack.extend((v, f"{where}[{i}]", depth + 1) for i, v in enumerate(item))
    return None


def _checked_overrides(overrides: Any) -> dict[str, Any]:
    """``overrides`` as a dict of dotted names (strings) to values that nest no deeper than a field's."""
    if overrides is None:
        return {}
    if not isinstance(overrides, Mapping) or not all(isinstance(key, str) for key in overrides):
        raise invalid("overrides", overrides, "a mapping of dotted field names to values, e.g. {'seed': 3}")
    for key, value in overrides.items():
        deep = _too_deep(value)
        if deep is not None:
            detail = f"{key} = a value nested more than {MAX_NESTING} levels deep; allowed: a field's value"
            raise InputError(f"(override {key}): {detail}", field=key, override=True, detail=detail)
    return dict(overrides)


def load_scene(name_or_path: str | os.PathLike[str], overrides: dict[str, Any] | None = None) -> Scene:
    """Read, override and validate a scene given by shipped name or TOML path.

    ``overrides`` maps dotted fields to values, e.g. ``{"intruder.density_ratio": 0.2, "seed": 3}``;
    they are validated exactly like the file. Raises :class:`InputError` naming the file, the field,
    the value and what is allowed.
    """
    from .inputs import read_text

    if isinstance(name_or_path, bool) or not isinstance(name_or_path, (str, os.PathLike)):
        raise invalid("name_or_path", name_or_path, "a shipped scene's name or a path to a TOML file")
    overrides = _checked_overrides(overrides)
    path = resolve_scene_path(os.fspath(name_or_path))
    text = read_text(path, limit=SCENE_LIMIT_BYTES, allowed=SCENE_ALLOWED)
    if text.startswith("\ufeff"):
        raise InputError(f"{path}: starts with a byte-order mark (BOM, bytes ef bb bf), which TOML does not allow; "
                         "save it as UTF-8 without a BOM")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    except RecursionError:
        raise InputError(f"{path}: nested too deeply to read; a scene's tables are one level deep") from None
    return scene_from_dict(raw, source=str(path), name=path.stem, overrides=overrides)


def _fail(source: str, dotted: str, value: Any, allowed: str, via_override: bool) -> InputError:
    where = f"{source} (override {dotted})" if via_override else source
    shown = "(absent)" if value is _ABSENT else _show(value)
    what = allowed if allowed.startswith("unknown field") else f"allowed: {allowed}"
    detail = f"{dotted} = {shown}: {what}"
    return InputError(f"{where}: {detail}", field=dotted, value=None if value is _ABSENT else value, allowed=allowed,
                      source=source, override=via_override, detail=detail)


_ABSENT = object()


def _show(value: Any) -> str:
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def _apply_overrides(raw: dict, overrides: dict[str, Any], source: str) -> None:
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        if len(parts) == 1:
            if parts[0] in ALL_SECTIONS:
                raise _fail(source, dotted, value, f"a field of [{parts[0]}], e.g. {parts[0]}."
                            f"{next(iter(_section_fields(ALL_SECTIONS[parts[0]])))}", True)
            if parts[0] not in TOP_LEVEL:
                raise _fail(source, dotted, value, "unknown field; known: " + _suggest(dotted), True)
            raw[parts[0]] = value
            continue
        if len(parts) != 2 or parts[0] not in ALL_SECTIONS or parts[1] not in _section_fields(ALL_SECTIONS[parts[0]]):
            raise _fail(source, dotted, value, "unknown field; known: " + _suggest(dotted), True)
        table = raw.setdefault(parts[0], {})
        if not isinstance(table, dict):
            raise _fail(source, parts[0], table, "a table", False)
        # an override of one replaces the file's other (either determines the other); overriding both is the
        # same contradiction as a file setting both, and is refused the same way (by _resolve_shaking)
        if dotted == "shaking.gamma" and "shaking.amplitude_m" not in overrides:
            table.pop("amplitude_m", None)
        elif dotted == "shaking.amplitude_m" and "shaking.gamma" not in overrides:
            table.pop("gamma", None)
        table[parts[1]] = value


def _section_fields(cls) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls)}


def _all_dotted() -> list[str]:
    names = list(TOP_LEVEL)
    for section, cls in ALL_SECTIONS.items():
        names += [f"{section}.{n}" for n in _section_fields(cls)]
    return names


def _suggest(dotted: str) -> str:
    """The fields that could have been meant, for an unknown-field message."""
    import difflib

    section = dotted.split(".")[0]
    if section in ALL_SECTIONS:
        known = [f"{section}.{n}" for n in _section_fields(ALL_SECTIONS[section])]
    else:
        known = [f"[{name}]" for name in ALL_SECTIONS] + list(TOP_LEVEL)
    close = difflib.get_close_matches(dotted, _all_dotted(), n=1, cutoff=0.75)
    hint = f" (perhaps {close[0]}?)" if close else ""
    return ", ".join(known) + hint


def scene_from_dict(raw: dict, source: str = "<scene>", name: str = "scene",
                    overrides: dict[str, Any] | None = None) -> Scene:
    """Validate a parsed scene table (plus overrides) into a :class:`Scene`.

    ``raw`` is what a TOML file holds, e.g. ``{"duration_s": 3.0, "beads": {"count": 120}}``: only what
    differs from the defaults. This is how to build a scene in code.
    """
    if raw is not None and not isinstance(raw, Mapping):
        raise invalid("raw", raw, "a table (dict) of fields and [sections], e.g. {'beads': {'count': 120}}")
    for argument, text in (("source", source), ("name", name)):
        if not isinstance(text, str):
            raise invalid(argument, text, "a string")
    overrides = _checked_overrides(overrides)
    deep = _too_deep(raw)
    if deep is not None:
        raise InputError(f"{source}: {deep}: nested more than {MAX_NESTING} levels deep; a scene's [sections] are "
                         "one level deep and hold numbers, strings, true/false or [low, high]", field=deep,
                         source=source, detail=f"{deep}: nested more than {MAX_NESTING} levels deep")
    given = json.loads(json.dumps(raw, default=str)) if raw else {}  # private deep copies
    raw = json.loads(json.dumps(given))
    _apply_overrides(raw, overrides, source)
    over = set(overrides)

    def check(dotted: str, value: Any, chk: Check) -> Any:
        if value is None and chk.optional:
            return None
        try:
            return chk.coerce(value)
        except ValueError:
            raise _fail(source, dotted, value, chk.allowed(), dotted in over) from None

    values: dict[str, Any] = {}
    for key, value in raw.items():
        if key in ALL_SECTIONS:
            if not isinstance(value, dict):
                raise _fail(source, key, value, f"a table [{key}]", key in over)
            continue
        if key not in TOP_LEVEL:
            raise _fail(source, key, value, "unknown field; known: " + _suggest(key), key in over)
        values[key] = check(key, value, TOP_LEVEL[key])
    for key, default in TOP_DEFAULTS.items():
        values.setdefault(key, default)

    sections: dict[str, Any] = {}
    for section, cls in ALL_SECTIONS.items():
        table = raw.get(section, {})
        known = _section_fields(cls)
        kwargs = {}
        for key, value in table.items():
            dotted = f"{section}.{key}"
            if key not in known:
                raise _fail(source, dotted, value, "unknown field; known: " + _suggest(dotted), dotted in over)
            kwargs[key] = check(dotted, value, known[key].metadata["check"])
        sections[section] = cls(**kwargs)

    sections["shaking"] = _resolve_shaking(sections["shaking"], raw.get("shaking", {}), source, over)
    if "expect" in raw and not any(getattr(sections["expect"], name) is not None for name in Expect.CRITERIA):
        raise _fail(source, "expect", raw["expect"], "at least one of " + ", ".join(
            f"expect.{name}" for name in Expect.CRITERIA) + " (precision and max_seeds only say how to measure)",
            any(key.startswith("expect.") for key in over))
    scene = Scene(name=name, source=source, **values, **sections, table=given, overrides=overrides)
    _check_relations(scene, source, over)
    return scene


def validate_scene(scene: Any, name: str = "scene") -> Scene:
    """``scene`` itself when it is a valid :class:`Scene`, else :class:`InputError` (argument ``name``).

    A scene changed with ``dataclasses.replace`` skipped the checks of :func:`load_scene`; the entry points
    (``sb.run``, ``sb.sweep``, ``Experiment``, ...) check it again: every field and relation, as the file's
    (milliseconds), and Γ and the amplitude against each other (replace one and the other is stale).
    """
    if not isinstance(scene, Scene):
        raise invalid(name, scene, "a Scene (from load_scene or scene_from_dict)")
    raw: dict[str, Any] = {key: getattr(scene, key) for key in TOP_LEVEL}
    for section, cls in ALL_SECTIONS.items():
        value = getattr(scene, section)
        if not isinstance(value, cls):
            raise _fail(scene.source, section, value, f"a {cls.__name__} section (change a scene with "
                        "with_overrides, or dataclasses.replace of its sections)", False)
        table = {k: v for k, v in dataclasses.asdict(cast(Any, value)).items() if v is not None}
        if table:  # an [expect] with nothing set is no [expect] table
            raw[section] = table
    raw["shaking"].pop("amplitude_m", None)  # resolved from gamma again, then compared
    rebuilt = scene_from_dict(raw, source=f"{scene.source} (as changed)", name=scene.name)
    given, resolved = scene.shaking.amplitude_m, cast(float, rebuilt.shaking.amplitude_m)  # resolved: never None
    if not (isinstance(given, (int, float)) and math.isclose(given, resolved, rel_tol=1e-9)):
        raise _fail(f"{scene.source} (as changed)", "shaking.amplitude_m", given, f"the amplitude shaking.gamma = {scene.shaking.gamma:g}"
                    f" gives ({resolved:.6g} m); change the drive with with_overrides, which keeps both", False)
    return scene


def _resolve_shaking(shaking: Shaking, table: dict, source: str, over: set[str]) -> Shaking:
    if shaking.gamma is not None and shaking.amplitude_m is not None:
        raise _fail(source, "shaking.amplitude_m", shaking.amplitude_m,
                    "set shaking.gamma or shaking.amplitude_m, not both (either one determines the other)",
                    "shaking.amplitude_m" in over)
    args = (shaking.waveform, shaking.frequency_hz, shaking.tap_duration_s)
    if shaking.amplitude_m is None:
        gamma = 4.7 if shaking.gamma is None else shaking.gamma
        return dataclasses.replace(shaking, gamma=gamma, amplitude_m=_drive.amplitude_for_gamma(args[0], gamma, *args[1:]))
    gamma = _drive.gamma_for_amplitude(args[0], shaking.amplitude_m, *args[1:])
    if gamma > 100:
        raise _fail(source, "shaking.amplitude_m", shaking.amplitude_m,
                    f"an amplitude giving Γ <= 100 (this one gives Γ = {gamma:.3g})", "shaking.amplitude_m" in over)
    return dataclasses.replace(shaking, gamma=gamma)


def _check_relations(scene: Scene, source: str, over: set[str]) -> None:
    """Checks that involve several fields: sizes that fit, steps that resolve the drive."""

    def fail(dotted: str, value: Any, allowed: str) -> InputError:
        return _fail(source, dotted, value, allowed, dotted in over)

    box, beads, intr, shaking, solver = scene.box, scene.beads, scene.intruder, scene.shaking, scene.solver
    r_max = max_bead_radius(scene)
    if 2 * r_max * 4 > box.width_m:
        raise fail("beads.radius_m", beads.radius_m, f"a radius whose discs fit 4 across the {box.width_m:g} m box "
                   f"(at most {box.width_m / 8 / (1 + beads.radius_spread):.4g} m)")
    if intr.radius_m < beads.radius_m:
        raise fail("intruder.radius_m", intr.radius_m, f"at least the bead radius ({beads.radius_m:g} m)")
    max_intruder = (box.width_m - 4 * 2 * r_max) / 2
    if intr.radius_m > max_intruder:
        raise fail("intruder.radius_m", intr.radius_m,
                   f"a radius leaving two bead diameters each side in the {box.width_m:g} m box "
                   f"(at most {max_intruder:.4g} m)")
    bed = predicted_bed_height(scene)
    per_row, rows, spacing = lattice_rows(scene)
    fill_limit = MAX_FILL_FRACTION * box.height_m
    if bed > fill_limit or (rows + 1) * spacing > box.height_m:
        most = int((fill_limit * RANDOM_CLOSE_PACKING_2D * box.width_m - math.pi * intr.radius_m**2)
                   / mean_bead_area(scene))
        most = min(most, int((box.height_m / spacing - 2) * per_row))
        raise fail("beads.count", beads.count,
                   f"at most {max(most, 0)} beads of radius {beads.radius_m:g} m in this box "
                   f"(these would settle {bed:.3g} m deep; the bed may fill {MAX_FILL_FRACTION:.0%} of the "
                   f"{box.height_m:g} m height)")
    if 2 * intr.radius_m > bed:
        raise fail("intruder.radius_m", intr.radius_m,
                   f"a diameter below the settled bed height ({bed:.3g} m with {beads.count} beads)")
    period = 1.0 / shaking.frequency_hz
    if solver.dt_s > period / 20:
        raise fail("solver.dt_s", solver.dt_s, f"at most 1/20 of the drive period ({period / 20:.3g} s)")
    if shaking.waveform == "tap":
        if shaking.tap_duration_s >= period:
            raise fail("shaking.tap_duration_s", shaking.tap_duration_s,
                       f"shorter than the tap period 1/frequency_hz ({period:.3g} s)")
        if solver.dt_s > shaking.tap_duration_s / 20:
            raise fail("solver.dt_s", solver.dt_s,
                       f"at most 1/20 of shaking.tap_duration_s ({shaking.tap_duration_s / 20:.3g} s)")
    if solver.dt_s > scene.duration_s:
        raise fail("solver.dt_s", solver.dt_s, f"at most duration_s ({scene.duration_s:g} s)")
    if 2 * scene.tracker.margin_m >= bed - 2 * intr.radius_m and scene.tracker.margin_m > 0:
        raise fail("tracker.margin_m", scene.tracker.margin_m,
                   f"less than half the room the intruder has in the bed ({(bed - 2 * intr.radius_m) / 2:.3g} m)")
    # Lighter than the stress map validates, contacts break, and far lighter (1e-31 bead masses) the engine's step
    # never returns: refused. Heavier ones the engine represents (the gas field's tests run 7e4 bead masses stably):
    # they run, outside the validated range (guards.mass_hint names the density ratio when a guard trips)
    low = density_ratio_range(scene)[0]
    if intr.density_ratio < low:
        raise fail("intruder.density_ratio", intr.density_ratio,
                   f"at least {low:.3g} for this intruder and these beads (it would weigh "
                   f"{predicted_mass_ratio(scene):.2g} bead masses; the stress map validates "
                   f"{MASS_RATIO_VALIDATED[0]:g}-{MASS_RATIO_VALIDATED[1]:g}, and far lighter ones hang the engine; "
                   f"predicted at the bed's random close packing {RANDOM_CLOSE_PACKING_2D:g}, as the settled density "
                   "is known only after settling)")


def field_docs() -> list[tuple[str, str, str]]:
    """(dotted name, default, description) for every field, for docs/manual.md and `sandbox fields`."""
    rows = [(k, _show(TOP_DEFAULTS[k]), f"{TOP_DOCS[k]} ({TOP_LEVEL[k].allowed()})") for k in TOP_LEVEL]
    for section, cls in ALL_SECTIONS.items():
        for f in dataclasses.fields(cls):
            default = "—" if f.default is None else _show(f.default)
            rows.append((f"{section}.{f.name}", default, f"{f.metadata['doc']} ({f.metadata['check'].allowed()})"))
    return rows
