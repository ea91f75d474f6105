"""The world: one object that owns the pymunk Space, the box, the beads and the intruder.

Nothing else steps the Space. Everything else (tracker, guards, renderer, video, viewer,
benchmarks) reads from a :class:`World` through its observation methods.

Frames
------
``container``
    The box is static with its inner floor at y = 0 and the drive enters as the apparent
    gravity ``−g − a_box(t)`` (``g(Γ cos ωt − 1)`` for a sine), set once per step.
``lab``
    The box is a kinematic body that follows ``y_box(t)`` exactly (position reset from the step
    count every step, velocity the secant to the next step) under plain gravity ``−g``.

Observations are always in the container frame (heights above the inner floor), so the two
frames can be compared directly.

Units are SI throughout. The contact settings that pymunk expresses in its own length unit
(``collision_slop``, the spatial hash cell) are scaled with the bead radius: pymunk's defaults are
for pixels, and a 0.1 m slop would let millimetre discs sink into each other freely.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pymunk.batch

from .drive import STANDARD_GRAVITY
from .gas import NoGas, SolidVelocityProbe, intruder_gas_coefficient, make_gas
from .geometry import intruder_start, lattice_pitch, lattice_sites
from .scene import Scene

_BODY_FIELDS = pymunk.batch.BodyFields.POSITION | pymunk.batch.BodyFields.VELOCITY
_CONTACT_FIELDS = pymunk.batch.ArbiterFields.DISTANCE_1 | pymunk.batch.ArbiterFields.DISTANCE_2


def column_median(x: np.ndarray, values: np.ndarray, width_m: float, bead_radius_m: float, lowest: bool) -> float:
    """Median over columns two bead diameters wide of each column's highest (or lowest) value.

    With bead tops it is the bed's surface, with bead bottoms its underside; a few flying
    beads move single columns, not the median.
    """
    columns = max(1, int(width_m / (4 * bead_radius_m)))
    col = np.clip((x / width_m * columns).astype(np.intp), 0, columns - 1)
    extreme = np.full(columns, np.inf if lowest else -np.inf)
    (np.minimum if lowest else np.maximum).at(extreme, col, values)
    extreme = extreme[np.isfinite(extreme)]
    return float(np.median(extreme)) if extreme.size else 0.0


def _area_below(level: np.ndarray, centre: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Area of each disc below each height (discs along axis 0, levels along axis 1), exactly."""
    u = np.clip((level[None, :] - centre[:, None]) / radius[:, None], -1.0, 1.0)
    return radius[:, None] ** 2 * (u * np.sqrt(1.0 - u * u) + np.arcsin(u) + 0.5 * math.pi)


def solid_fraction_surface(y: np.ndarray, radii: np.ndarray, width_m: float, threshold: float,
                           intruder_y: float, intruder_radius: float, bin_m: float, window_bins: int = 5,
                           depth_m: float = 0.04) -> float:
    """Height where the bed's solid area fraction (beads over the width not taken by the intruder, in
    slabs of ``bin_m`` smoothed over ``window_bins``) last exceeds ``threshold``, interpolated.

    A loose, flying top layer then counts as above the bed: a column median of the top beads sits
    inside it. Searched in the top ``depth_m`` of the beads first (cheap), then over the whole bed.
    """
    top = float(np.max(y + radii)) if y.size else 0.0
    for lower in (max(0.0, top - depth_m), 0.0):
        edges = np.arange(lower, top + bin_m, bin_m)
        reach = y + radii > lower
        beads = np.diff(_area_below(edges, y[reach], radii[reach]), axis=1).sum(axis=0)
        intruder = np.diff(_area_below(edges, np.array([intruder_y]), np.array([intruder_radius]))[0])
        kernel = np.ones(window_bins)
        free = np.convolve(width_m * bin_m - intruder, kernel, "same")
        fraction = np.convolve(beads, kernel, "same") / np.maximum(free, 1e-12)
        centres = 0.5 * (edges[1:] + edges[:-1])
        dense = np.nonzero(fraction >= threshold)[0]
        if dense.size and (dense[-1] > window_bins or lower == 0.0):
            j = dense[-1]
            if j + 1 < fraction.size:
                t = (fraction[j] - threshold) / max(fraction[j] - fraction[j + 1], 1e-12)
                return float(centres[j] + t * (centres[j + 1] - centres[j]))
            return float(centres[j])
    return 0.0


def substeps_for(solver, drive, bead_radius_m: float) -> int:
    """Physics steps per scene step: enough that the drive's peak speed moves a disc at most
    ``solver.max_travel_ratio`` bead radii per step (1 when that is 0 or already so).

    A violent or coarse drive (high Γ, large dt) otherwise lets discs sink deep into each other
    or tunnel before pymunk, which has no continuous collision, sees the contact.
    """
    if solver.max_travel_ratio <= 0:
        return 1
    travel = solver.dt_s * drive.peak_velocity() / (solver.max_travel_ratio * bead_radius_m)
    return max(1, math.ceil(travel - 1e-9))


def configure_space(solver, bead_radius_m: float, bodies: int, step_s: float | None = None) -> tuple[pymunk.Space, str]:
    """A pymunk Space with the sandbox's contact settings, scaled to the bead radius.

    ``step_s`` is the physics step (``solver.dt_s`` unless substepping). Returns the space and
    the broadphase used. Shared by the world and the benchmarks, so what is validated is what ships.
    """
    step_s = solver.dt_s if step_s is None else step_s
    space = pymunk.Space()
    space.iterations = solver.iterations
    space.collision_slop = solver.slop_ratio * bead_radius_m
    # collision_bias is "fraction of overlap left after one second": remove the asked fraction
    # per step, whatever the step.
    space.collision_bias = (1.0 - solver.overlap_correction) ** (1.0 / step_s) if solver.overlap_correction < 1 else 0.0
    space.collision_persistence = solver.collision_persistence
    broadphase = solver.broadphase
    if broadphase == "auto":
        broadphase = "hash" if bodies >= 64 else "tree"
    if broadphase == "hash":
        space.use_spatial_hash(solver.hash_cell_diameters * 2 * bead_radius_m, max(1000, 6 * (bodies + 1)))
    return space, broadphase


class World:
    """A shaken box of discs with one intruder, built from a scene and settled.

    ``World(scene)`` builds the bed reproducibly from ``scene.seed`` (radii and jittered lattice
    placement), drops it under plain gravity for ``scene.settle_s``, measures the settled bed
    (height, packing fraction, bulk density ρm) and gives the intruder its mass from
    ``intruder.density_ratio · ρm``. Shaking time then starts at t = 0, step 0.
    """

    def __init__(self, scene: Scene, settle: bool = True):
        self.scene = scene
        self.drive = scene.drive()
        self.dt = scene.solver.dt_s
        self.substeps = substeps_for(scene.solver, self.drive, scene.beads.radius_m)
        self.physics_dt = self.dt / self.substeps
        self.step_count = 0  # shaking steps taken; t = step_count * dt
        self.gravity = STANDARD_GRAVITY
        self.frame = scene.solver.frame
        self.rng = np.random.default_rng(scene.seed)
        self.space = self._make_space()
        self._box_body = self._make_box()
        self.bead_radii, self.beads = self._make_beads()
        self.intruder = self._make_intruder()
        self._body_buffer = pymunk.batch.Buffer()
        self._contact_buffer = pymunk.batch.Buffer()
        self._bead_rows, self._intruder_row = self._batch_layout()
        self.mean_bead_radius = float(self.bead_radii.mean())
        self.bed_height_m = float("nan")
        self.packing_fraction = float("nan")
        self.bulk_density_kg_m3 = float("nan")
        self.settle_max_speed_m_s = float("nan")
        self.gas = NoGas()  # the bed's bulk density picks the gas model's rates: set after settling
        self.wall_friction = None  # the front/back walls' friction (box.front_back_friction): set after settling
        self._velocity_probe = SolidVelocityProbe(
            self.space, np.append(self._bead_rows, self._intruder_row),
            np.append(self.bead_radii, self.scene.intruder.radius_m), self._batch_rows)
        self._intruder_gas_factor = 0.0
        # the per-step guard: the intruder's centre must stay within the box's outer faces (beyond them it has
        # gone through a wall; a dip into a wall's thickness is the contacts' business, which push it back and
        # the strobe's overlap and escape guards judge); a comparison with NaN is false, so a non-finite
        # state stops it too
        reach = scene.box.wall_thickness_m + scene.guards.escape_tolerance_ratio * self.mean_bead_radius
        self._inside = (-reach, scene.box.width_m + reach, -reach, scene.box.height_m + reach)
        self.halted: dict | None = None  # set when the per-step guard stopped the stepping
        if settle:
            self.settle()

    # ------------------------------------------------------------------ construction
    def _make_space(self) -> pymunk.Space:
        space, self.broadphase = configure_space(self.scene.solver, self.scene.beads.radius_m, self.scene.beads.count,
                                                 self.physics_dt)
        space.gravity = (0.0, -self.gravity)
        return space

    def _make_box(self) -> pymunk.Body | None:
        box = self.scene.box
        w, h, t = box.width_m, box.height_m, box.wall_thickness_m
        if self.frame == "lab":
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = (0.0, self.drive.displacement_at(0.0))
            self.space.add(body)
        else:
            body = self.space.static_body
        half = t / 2
        # Thick segments whose inner faces are the box's inner faces.
        walls = [
            pymunk.Segment(body, (-t, -half), (w + t, -half), half),  # floor
            pymunk.Segment(body, (-half, -t), (-half, h + t), half),  # left
            pymunk.Segment(body, (w + half, -t), (w + half, h + t), half),  # right
            pymunk.Segment(body, (-t, h + half), (w + t, h + half), half),  # lid
        ]
        for wall in walls:
            wall.friction = box.friction
            wall.elasticity = box.elasticity
        self.space.add(*walls)
        self.walls = walls
        return body if self.frame == "lab" else None

    def _intruder_start(self) -> tuple[float, float]:
        """Intruder centre in lattice coordinates: start_depth of the way down the loose bed."""
        return intruder_start(self.scene)

    def _make_beads(self) -> tuple[np.ndarray, list[pymunk.Body]]:
        beads = self.scene.beads
        pitch = lattice_pitch(self.scene)
        sites = lattice_sites(self.scene, self._intruder_start())
        if len(sites) < beads.count:  # the scene checks make this unreachable; keep it loud
            raise RuntimeError(f"lattice holds {len(sites)} of {beads.count} beads")
        radii = beads.radius_m * (1 + beads.radius_spread * self.rng.uniform(-1.0, 1.0, beads.count))
        slack = (pitch - 2 * radii) / 2
        jitter = self.rng.uniform(-1.0, 1.0, beads.count) * slack
        offset = self.box_offset_m()
        depth = self.scene.box.depth_m
        bodies = []
        shapes = []
        for (x, y), r, dx in zip(sites, radii, jitter):
            mass = beads.density_kg_m3 * math.pi * r * r * depth
            body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0, r))
            body.position = (x + dx, y + offset)
            shape = pymunk.Circle(body, r)
            shape.friction = beads.friction
            shape.elasticity = beads.elasticity
            bodies.append(body)
            shapes.append(shape)
        for body, shape in zip(bodies, shapes):
            self.space.add(body, shape)
        return radii, bodies

    def _make_intruder(self) -> pymunk.Body:
        spec = self.scene.intruder
        # Provisional mass (bead density) for settling; the real one needs the settled bed's ρm.
        mass = self.scene.beads.density_kg_m3 * math.pi * spec.radius_m**2 * self.scene.box.depth_m
        body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0, spec.radius_m))
        x, y = self._intruder_start()
        body.position = (x, y + self.box_offset_m())
        shape = pymunk.Circle(body, spec.radius_m)
        shape.friction = spec.friction
        shape.elasticity = spec.elasticity
        self.space.add(body, shape)
        self.intruder_shape = shape
        return body

    def _batch_layout(self) -> tuple[np.ndarray, int]:
        """Rows of beads and intruder in pymunk.batch's body order (it lists every non-static body)."""
        buf = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(self.space, pymunk.batch.BodyFields.BODY_ID, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.uint64).copy()
        row_of = {int(body_id): row for row, body_id in enumerate(ids)}
        self._batch_rows = len(ids)
        self._batch_ids = ids  # each row's body id (the wall friction maps contacts to rows with it)
        beads = np.array([row_of[b.id] for b in self.beads], dtype=np.intp)
        return beads, row_of[self.intruder.id]

    # ------------------------------------------------------------------ settling
    def settle(self) -> None:
        """Drop the bed under plain gravity for settle_s, then measure it and weigh the intruder."""
        steps = int(round(self.scene.settle_s / self.physics_dt))
        self.space.gravity = (0.0, -self.gravity)
        for _ in range(steps):
            self.space.step(self.physics_dt)
        positions, velocities = self.bead_state()
        self.settle_max_speed_m_s = float(np.sqrt((velocities**2).sum(axis=1)).max()) if len(velocities) else 0.0
        self.bed_height_m = self.surface_height(positions)
        bead_area = float(np.sum(math.pi * self.bead_radii**2))
        intruder_area = math.pi * self.scene.intruder.radius_m**2
        bed_area = self.scene.box.width_m * self.bed_height_m - intruder_area
        self.packing_fraction = bead_area / bed_area
        self.bulk_density_kg_m3 = self.scene.beads.density_kg_m3 * self.packing_fraction
        self.gas = self._make_gas()
        self.wall_friction = self._make_wall_friction()
        self.set_density_ratio(self.scene.intruder.density_ratio)
        self.step_count = 0

    def _make_gas(self):
        spec = self.scene.gas
        if spec.model != "field":
            return make_gas(spec, self.bulk_density_kg_m3, self.physics_dt)
        from .gas_field import GasField

        return GasField(spec, width_m=self.scene.box.width_m, box_height_m=self.scene.box.height_m,
                        bed_height_m=self.bed_height_m, depth_m=self.scene.box.depth_m,
                        bead_radius_m=self.scene.beads.radius_m, bead_radii=self.bead_radii,
                        bead_density_kg_m3=self.scene.beads.density_kg_m3, packing_fraction=self.packing_fraction,
                        intruder_radius_m=self.scene.intruder.radius_m, dt_s=self.physics_dt,
                        bead_rows=self._bead_rows, intruder_row=self._intruder_row, batch_rows=self._batch_rows)

    def _make_wall_friction(self):
        """The front/back walls' friction, or None for a pure 2D bed (it acts from the first shaking step:
        the bed settles without it, so a scene with and without it starts from the same packing)."""
        box = self.scene.box
        if not box.front_back_friction:
            return None
        from .wall_friction import WallFriction

        rows = np.append(self._bead_rows, self._intruder_row)
        radii = np.append(self.bead_radii, self.scene.intruder.radius_m)
        masses = np.array([body.mass for body in self.beads] + [self.intruder.mass])
        return WallFriction(self._batch_ids, mu_k=box.front_back_friction, cell_thickness_m=box.cell_thickness_m,
                            rows=rows, radii=radii, masses=masses, intruder_row=self._intruder_row)

    def set_density_ratio(self, density_ratio: float) -> None:
        """Give the intruder density ``density_ratio · ρm`` (allowed at any time, e.g. live in the viewer)."""
        if not (density_ratio > 0 and math.isfinite(density_ratio)):
            raise ValueError(f"density ratio must be a finite number > 0, got {density_ratio!r}")
        radius = self.scene.intruder.radius_m
        mass = density_ratio * self.bulk_density_kg_m3 * math.pi * radius**2 * self.scene.box.depth_m
        self.intruder.mass = mass
        self.intruder.moment = pymunk.moment_for_circle(mass, 0, radius)
        self.density_ratio = density_ratio
        # the gas's correction force on the intruder per unit bed acceleration: (ρm − ρi) V_i, with the
        # intruder's own drag implicit for the Darcy gas (see sandbox/core/gas.py), so a light one stays stable
        volume = math.pi * radius**2 * self.scene.box.depth_m
        stiffness = 0.0
        if self.gas.name == "darcy":
            weight = float(self._velocity_probe.weights[self._intruder_row])
            stiffness = self.gas.rate_per_s / density_ratio * weight * self.physics_dt
        self._intruder_gas_factor = intruder_gas_coefficient(self.bulk_density_kg_m3, density_ratio, volume, stiffness)

    def set_gamma(self, gamma: float) -> None:
        """Change the drive's Γ (same waveform and frequency); the phase carries on from the step count."""
        from .drive import Drive, amplitude_for_gamma

        s = self.scene.shaking
        amplitude = amplitude_for_gamma(s.waveform, gamma, s.frequency_hz, s.tap_duration_s)
        self.drive = Drive(s.waveform, s.frequency_hz, amplitude, s.tap_duration_s)

    # ------------------------------------------------------------------ stepping
    @property
    def time_s(self) -> float:
        return self.step_count * self.dt

    def step(self, steps: int = 1) -> None:
        """Advance ``steps`` scene steps (each ``substeps`` physics steps). The drive is evaluated
        from the integer physics-step count, never from an accumulated time.

        After every physics step the intruder's centre is checked (finite, within the box's outer faces):
        when it is not, stepping stops there and :attr:`halted` says where and when (the experiment's guards then
        stop the run). Nothing steps a halted world.
        """
        if self.halted is not None:
            return
        first = self.step_count * self.substeps
        count = steps * self.substeps
        if self.gas.name == "field":
            done = self._physics_steps_with_field(first, count)
        elif self.gas.name != "none" or self.wall_friction is not None:
            done = self._physics_steps_with_gas(first, count)
        else:
            done = self._physics_steps(first, count)
        if done < count:
            self.step_count += -(-done // self.substeps)
            x, y = self.intruder.position
            vx, vy = self.intruder.velocity
            self.halted = {"physics_step": first + done, "time_s": (first + done) * self.physics_dt,
                           "intruder_x_m": x, "intruder_y_m": y - self.box_offset_m(), "intruder_vx_m_s": vx,
                           "intruder_vy_m_s": vy - self.box_velocity_m_s()}
            return
        self.step_count += steps

    def _outside(self, y_box: float) -> bool:
        """True when the intruder's centre is not inside the box (or not finite). ``y_box``: the box's height."""
        x, y = self.intruder.position
        x0, x1, y0, y1 = self._inside
        return not (x0 < x < x1 and y0 < y - y_box < y1)

    def _physics_steps(self, first: int, count: int) -> int:
        """Returns the physics steps taken: ``count``, or fewer when the intruder left the box."""
        space_step = self.space.step
        dt = self.physics_dt
        outside = self._outside
        if self.frame == "container":
            apparent_gravity = self.drive.apparent_gravity_at
            space = self.space
            for n in range(first, first + count):
                # midpoint of the step: second-order accurate velocity for a time-varying g
                space.gravity = (0.0, apparent_gravity((n + 0.5) * dt))
                space_step(dt)
                if outside(0.0):
                    return n - first + 1
        else:
            box = self._box_body
            displacement = self.drive.displacement_at
            y_next = displacement(first * dt)
            for n in range(first, first + count):
                y_now, y_next = y_next, displacement((n + 1) * dt)
                box.position = (0.0, y_now)
                box.velocity = (0.0, (y_next - y_now) / dt)
                space_step(dt)
                if outside(y_next):
                    return n - first + 1
        return count

    def _physics_steps_with_gas(self, first: int, count: int) -> int:
        """As :meth:`_physics_steps`, plus the gas (the bed's acceleration rides on gravity, the intruder gets its
        correction) and the front/back walls' friction (vacuum with friction comes here too)."""
        space, dt, gas, intruder = self.space, self.physics_dt, self.gas, self.intruder
        friction = self.wall_friction
        apparent_gravity = self.drive.apparent_gravity_at
        displacement = self.drive.displacement_at
        probe = self._velocity_probe.mean_vertical_velocity if gas.needs_state else None
        factor = self._intruder_gas_factor
        outside = self._outside
        lab = self.frame == "lab"
        box = self._box_body
        y_next = displacement(first * dt) if lab else 0.0
        for n in range(first, first + count):
            g_eff = apparent_gravity((n + 0.5) * dt)
            if lab:
                y_now, y_next = y_next, displacement((n + 1) * dt)
                box_velocity = (y_next - y_now) / dt
                box.position = (0.0, y_now)
                box.velocity = (0.0, box_velocity)
            else:
                box_velocity = 0.0
            relative = probe() - box_velocity if probe is not None else 0.0
            if not -1e30 < relative < 1e30:  # a disc went non-finite: stop before the spatial hash sees it
                return n - first
            bed_acceleration = gas.bed_acceleration(g_eff, relative)
            space.gravity = (0.0, (-self.gravity if lab else g_eff) + bed_acceleration)
            if friction is None:
                intruder.force = (0.0, factor * bed_acceleration)
            else:
                force = friction.force
                force[:] = 0.0
                force[self._intruder_row, 1] = factor * bed_acceleration
                friction.add(space, self._read_bodies(), box_velocity, intruder.mass, dt, force)
                friction.push_own(space)
            space.step(dt)
            if outside(y_next):
                return n - first + 1
        return count

    def _physics_steps_with_field(self, first: int, count: int) -> int:
        """As :meth:`_physics_steps`, with the resolved gas field setting every body's force each step."""
        space, dt, gas, intruder = self.space, self.physics_dt, self.gas, self.intruder
        friction = self.wall_friction
        lab = self.frame == "lab"
        apparent_gravity = self.drive.apparent_gravity_at
        displacement = self.drive.displacement_at
        box = self._box_body
        y_next = displacement(first * dt) if lab else 0.0
        y_now = box_velocity = 0.0
        for n in range(first, first + count):
            if lab:
                y_now, y_next = y_next, displacement((n + 1) * dt)
                box_velocity = (y_next - y_now) / dt
                box.position = (0.0, y_now)
                box.velocity = (0.0, box_velocity)
            else:
                space.gravity = (0.0, apparent_gravity((n + 0.5) * dt))
            state = self._read_bodies()
            gas.apply(state, y_now, box_velocity, intruder.mass)
            if friction is not None:
                friction.add(space, state, box_velocity, intruder.mass, dt, gas.force)
            gas.push(space)
            space.step(dt)
            if self._outside(y_next):
                return n - first + 1
        return count

    # ------------------------------------------------------------------ observation
    def box_offset_m(self, t: float | None = None) -> float:
        """Box displacement at t (now by default): the lab frame's floor height; 0 in the container frame."""
        if self.frame == "container":
            return 0.0
        return self.drive.displacement_at(self.time_s if t is None else t)

    def box_velocity_m_s(self) -> float:
        if self.frame == "container":
            return 0.0
        return float(self.drive.velocity(self.time_s))

    def bead_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Bead positions and velocities, each (N, 2), in the container frame (one batch read)."""
        state = self._read_bodies()
        pos = state[self._bead_rows, 0:2].copy()
        vel = state[self._bead_rows, 2:4].copy()
        if self.frame == "lab":
            pos[:, 1] -= self.box_offset_m()
            vel[:, 1] -= self.box_velocity_m_s()
        return pos, vel

    def all_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities of every disc, beads then intruder last, container frame."""
        state = self._read_bodies()
        rows = np.append(self._bead_rows, self._intruder_row)
        pos = state[rows, 0:2].copy()
        vel = state[rows, 2:4].copy()
        if self.frame == "lab":
            pos[:, 1] -= self.box_offset_m()
            vel[:, 1] -= self.box_velocity_m_s()
        return pos, vel

    def _read_bodies(self) -> np.ndarray:
        buf = self._body_buffer
        buf.clear()
        pymunk.batch.get_space_bodies(self.space, _BODY_FIELDS, buf)
        return np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(self._batch_rows, 4)

    def intruder_position(self) -> tuple[float, float]:
        """Intruder centre (m) in the container frame."""
        p = self.intruder.position
        return p.x, p.y - self.box_offset_m()

    def surface_height(self, positions: np.ndarray | None = None) -> float:
        """Bed surface height (m): median over columns two bead diameters wide of the highest bead top."""
        if positions is None:
            positions, _ = self.bead_state()
        return column_median(positions[:, 0], positions[:, 1] + self.bead_radii, self.scene.box.width_m,
                             self.scene.beads.radius_m, lowest=False)

    def dense_surface_height(self, positions: np.ndarray | None = None) -> float:
        """The bed's surface from its solid fraction (m): where it drops below half the settled value.

        ``positions``: every disc, intruder last (as :meth:`all_state` gives them).
        """
        if positions is None:
            positions, _ = self.all_state()
        return solid_fraction_surface(positions[:-1, 1], self.bead_radii, self.scene.box.width_m,
                                      0.5 * self.packing_fraction, float(positions[-1, 1]),
                                      self.scene.intruder.radius_m, 0.4 * self.mean_bead_radius)

    def base_height(self, positions: np.ndarray | None = None) -> float:
        """Height of the bed's underside (m): like :meth:`surface_height` with each column's lowest bead bottom.

        0 while the bed rests on the floor; the gap beneath it while it flies.
        """
        if positions is None:
            positions, _ = self.bead_state()
        return column_median(positions[:, 0], positions[:, 1] - self.bead_radii, self.scene.box.width_m,
                             self.scene.beads.radius_m, lowest=True)

    def max_penetration_m(self) -> float:
        """Deepest contact penetration (m) among the contacts pymunk holds now (0 when none)."""
        buf = self._contact_buffer
        buf.clear()
        pymunk.batch.get_space_arbiters(self.space, _CONTACT_FIELDS, buf)
        distances = np.frombuffer(buf.float_buf(), dtype=np.float64)
        return float(max(0.0, -distances.min())) if distances.size else 0.0
