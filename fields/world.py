"""The DEM world: a thin facade over the state, the neighbour grid, the contact pass,
the integrator and the reductions (one module each in fields/).

A `World` holds rigid clusters of circular elements (the ICA paper's Glued
Particle Method) in a container of straight walls, and advances them by
velocity Verlet with Hertz contacts found through a Verlet neighbour list
built on a uniform cell grid. Protocols change the world only through the
`set_*` methods, and read it only through the reductions and `state()`.

Three ways to step, one set of per-index loop bodies (fields/integrate.py,
grid.py, contacts.py):
- serial: a chunk of steps in one launch on one thread (one CPU thread, or
  beds up to `serial_below` elements, where nothing would be gained); each
  pair evaluated once (Newton's third law), summed in the same order;
- threads (CPU, several threads): a chunk in one launch of persistent threads
  meeting at spin barriers (fields/threads.py);
- launches (GPU): two launches a step (three when the list is rebuilt), each
  a few parallel loops over the elements or clusters.
Every force is summed in the same order on all three, so they give the same
state bit for bit (tests/test_invariants.py).

Equations: PHYSICS.md (shared) and the ICA paper (Wang, Huang & Xuan,
Powders 2023), cited where they are used (fields/laws.py).
"""

import os

import numpy as np
import taichi as ti

from .compile_speed import use_cfg_optimization_of
from .contacts import ContactForces
from .grid import NeighbourGrid
from .insert import InsertVerbs
from .integrate import Integrator
from .laws import ContactLaw
from .options import GUARD_DEMAND, EngineOptions, NeighbourOverflow, Topology   # noqa: F401 (re-exported)
from .reduce import Reductions, state_columns
from .state import StateFields
from .threads import ThreadedSteps

# What a checkpoint carries; bump when the meaning of a field changes, so that an
# older checkpoint is refused instead of misread.
CHECKPOINT_LAYOUT = 3   # 2: full (both-way) sorted neighbour lists with reverse slots, per-cluster stability
                        # maxima; 3: the lists packed end to end (nbr_start), no reverse slots
                        # (spare slots between lists since the in-place rebuild: a reader walks
                        # nbr_start[i] .. + nbr_count[i], which every layout-3 reader did)


@ti.data_oriented
class World(StateFields, NeighbourGrid, ContactForces, Integrator, Reductions, ThreadedSteps, InsertVerbs):
    def __init__(self, topo: Topology, walls: np.ndarray, bounds: tuple[float, ...],
                 options: EngineOptions, period=0.0):
        """A world of topo.dim dimensions (2 or 3: the columns of its element offsets).
        `walls`: 2-D segments (k, 2, 2); 3-D rows (k, 8) of kind, point, unit vector, radius
        (StateFields.wall_rows). `bounds`: the grid's lower corner then its upper one, m.
        `period`: the x period L, m, or 0 (no periodic side): the bed is periodic in x over
        [0, L), the neighbour grid wraps and every relative vector is a minimum image (grid.py).
        3-D: also a sequence of the periods along x and y (0 for a walled axis; z holds the
        floor): (Lx, Ly) wraps y over [0, Ly) too.
        L is read at run time (one compile serves every width); whether the bed is periodic
        at all is read when the kernels compile (a bed with side walls runs the code it ran
        before, bit for bit)."""
        self.opts = options
        use_cfg_optimization_of(topo.dim)   # (fields/compile_speed.py: 3-D compiles without Taichi's)
        periods = [float(v) for v in (period if isinstance(period, (tuple, list, np.ndarray)) else (period,))]
        if len(periods) > 2 or any(not (v >= 0.0) for v in periods) or (periods[1:] and periods[1] > 0.0
                                                                          and topo.dim != 3):
            raise ValueError(f"period {periods}: the periods along x (and y in 3-D), m, each 0 (walls) or above")
        self.period = periods[0]
        self.period_y = periods[1] if len(periods) > 1 else 0.0
        self.periodic_x = self.period > 0.0     # read when the kernels compile
        self.periodic_y = self.period_y > 0.0   # (3-D only: 2-D's y holds the floor)
        # per-contact tangential history kept: mindlin's displacement, coulomb's last force (fields/laws.py)
        self._history = options.tangential in ("mindlin", "coulomb")
        self.law = ContactLaw(options)
        self._allocate_state(topo, walls, options)
        self._allocate_grid(topo, bounds, options, self.vec)
        cfg = ti.lang.impl.current_cfg()
        self.on_cpu = cfg.arch in (ti.x64, ti.arm64)
        # Taichi's SPIR-V code runs a loop whose count is read at run time on a fixed grid of
        # 131 072 threads, which a software device (Mesa's lavapipe) runs one by one; there the
        # parallel loops run over the fields' capacity, compiled in, and skip the spare tail.
        # Read when the kernels compile, once per backend (the offline cache is per backend).
        self.fixed_grid = cfg.arch in (ti.vulkan, ti.metal, ti.opengl, ti.gles, ti.dx11)
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        # spin barriers want a core each: never more workers than the cores this process may use
        self._allocate_threads(min(cfg.cpu_max_num_threads, cores) if self.on_cpu else 1, topo)
        self.pair_n = ti.field(ti.i32, ())   # contacts(): touching pairs found so far
        self._upload(topo, walls)
        self.period_live[None] = self.period
        if self.periodic_y:
            self.period_y_live[None] = self.period_y
            self.cell_y_live[None] = self.cell_size_y
        self.load_joints(walls)
        self._load_cuts(*self._first_cuts)
        self.steps_done = 0
        self.thread_aborts = 0   # threaded chunks the pool could not staff (stepped serially)
        self._copies_stale = False   # the higher sides' history copies (grid.py), since a Newton pass
        self._primed = False

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _place_elements(self):
        self._place_body()

    @ti.kernel
    def _rebuild(self):
        self._rebuild_body(False)

    @ti.kernel
    def _forces(self, advance: ti.template()):
        self._forces_body(advance, False)

    @ti.kernel
    def _exact_copies(self):
        """Every pair's history copy in its higher element's slot, from the canonical slot (the
        serial and threaded passes keep only the canonical one exact; owner-computes reads both)."""
        for e in range(self.pos.shape[0] if ti.static(self.fixed_grid) else self.m_live[None]):
            if e < self.m_live[None]:
                self._copy_lower_histories(e, e)

    @ti.kernel
    def _prime_clusters(self):
        """The launches' priming before their rebuild: every cluster's _prime_one."""
        for c in range(self.x.shape[0] if ti.static(self.fixed_grid) else self.n_live[None]):
            if c < self.n_live[None]:
                self._prime_one(c)

    @ti.kernel
    def _gather(self, kick: ti.i32):
        self._gather_body(kick)

    @ti.kernel
    def _kick_drift(self):
        self._kick_drift_body()
        self._walls_step(1)   # (moving walls only: fields/walls.py)

    @ti.kernel
    def _forces_gather(self):
        self._forces_body(True, False)
        self._gather_body(1)

    @ti.kernel
    def _steps_serial(self, n: ti.i32, prime: ti.i32):
        """A chunk of steps in one launch on one thread (small beds: no launch overhead). With
        `prime` 1 it begins with the priming (World.prime) as its step -1, in the same code:
        the elements placed, the lists built, the forces at t (the history read, not advanced)
        and their gather, without a kick."""
        ti.loop_config(serialize=True)
        for s in range(-prime, n):
            step = ti.cast(s >= 0, ti.i32)   # 0 at the priming
            if s < 0:
                for c in range(self.n_live[None]):
                    self._prime_one(c)
                self.rebuild_needed[None] = 1
            elif s == 0:
                self._kick_drift_body()
            self._walls_step(step)   # (moving walls only: fields/walls.py)
            self._rebuild_body(True)
            self._forces_body(step, True)
            self._gather_kick_drift_body(step, step & ti.cast(s + 1 < n, ti.i32))

    # ------------------------------------------------------------------ driving
    def _check_overflow(self, flag: int | None = None) -> None:
        """NeighbourOverflow if the overflow flag (read now unless given) is set."""
        if flag is None:
            flag = int(self.overflow[None])
        if flag == 2:
            raise NeighbourOverflow(
                f"an element is within reach of more than {self.wall_slots} wall segments "
                "(World.WALL_SLOTS); use fewer, longer container.segments")
        if flag:
            raise NeighbourOverflow(
                f"an element has more than {self.opts.max_neighbours} neighbours within its "
                "contact radius plus the skin; raise neighbour.max_per_element")

    @property
    def stepping(self) -> str:
        """How a chunk is stepped: serial (one thread, one launch), threads (CPU, one launch)
        or launches (GPU, two or three a step); EngineOptions.stepping may force one."""
        if self.opts.stepping != "auto":
            return self.opts.stepping
        if self.m <= self.opts.serial_below or (self.on_cpu and self.threads == 1):
            return "serial"
        return "threads" if self.on_cpu else "launches"

    @property
    def serial(self) -> bool:
        return self.stepping == "serial"

    def rebuild(self) -> None:
        """Rebuild the cell grid and the neighbour list (count, scan, scatter, sort, list)."""
        self._rebuild_with_copies()
        self._check_overflow()

    def _rebuild_with_copies(self) -> None:
        """The rebuild, then every history copy exact: owner-computes reads both sides' slots."""
        self._rebuild()
        if self._history:
            self._exact_copies()

    def prime(self) -> None:
        """Place elements, build the neighbour list and compute the accelerations at t.

        On the CPU the stepping kernel does it, as a chunk of no steps that begins with the
        priming in its own rebuild and force pass: the priming's own kernels (six, with the
        history copies) took 0.84 s to translate and load at the start of the 3000-disk
        benchmark run (2-core AMD EPYC VM; the whole run took about 0.8 s less without them).
        The GPU's launches prime in those."""
        if self.stepping == "launches":
            self._prime_clusters()
            self.rebuild()
            self._forces(False)
            self._gather(0)
            self._copies_stale = False
        else:
            self._chunk(0, 1)
        self._primed = True

    def step(self, n_steps: int = 1) -> None:
        """Advance n_steps of velocity Verlet, rebuilding the neighbour list when needed."""
        if not self._primed:
            self.prime()
        self._chunk(n_steps, 0)
        self.steps_done += n_steps

    def _chunk(self, n_steps: int, prime: int) -> None:
        """n_steps steps in the stepping kernels (after the priming, `prime` 1 on the CPU), then
        the chunk's read-outs; NeighbourOverflow if a list ran out of slots."""
        mode = self.stepping
        if mode == "serial":
            self._steps_serial(n_steps, prime)
        elif mode == "threads":
            self.pin_workers()
            self._steps_threads(n_steps, prime)
        else:
            if self._history and self._copies_stale:
                self._exact_copies()
            for _ in range(n_steps):   # two or three launches a step, each a few parallel loops
                self._kick_drift()
                if self.rebuild_needed[None]:
                    self._rebuild_with_copies()
                self._forces_gather()
        self._copies_stale = mode != "launches"
        overflow, go = self._end_chunk()
        if mode == "threads" and go != 1:   # the pool did not give every worker a thread: nothing
            self.thread_aborts += 1         # was done, so this chunk steps serially instead
            self._steps_serial(n_steps, prime)
            overflow, _ = self._end_chunk()
        self._check_overflow(int(overflow))

    # ------------------------------------------------------------------ read-outs
    @property
    def rebuilds(self) -> int:
        return int(self.rebuild_count[None])

    @property
    def relayouts(self) -> int:
        """Rebuilds so far (in this process) that laid the lists out again: a list outgrew its slots."""
        return int(self.relayout_count[None])

    @property
    def contact_steps(self) -> int:
        """Contact-steps so far (touching element pairs and element-wall pairs, summed over steps)."""
        return self.contact_total

    @property
    def guarded_contact_steps(self) -> int:
        """Contact-steps so far whose force the last-resort guard changed (should be ~0)."""
        return self.guarded_total

    def stability(self) -> tuple[float, float]:
        """Largest explicit-step demand of any cluster since the last call, then reset.

        Returns (max over clusters and steps of sum_k c_k/m_k, 1/s; of sum_k k_k/m_k, 1/s^2):
        the step resolves every dashpot while dt x the first stays well below 1 and
        every spring while dt x sqrt(the second) stays well below 2 (PHYSICS.md).
        """
        damp, spring = (float(d) for d in self.demand_pending)   # (each chunk folds the fields' maxima)
        self.demand_pending = np.zeros(2)
        return damp, spring

    def kinetic_energy(self) -> tuple[float, float]:
        """Translational and rotational kinetic energy, J."""
        e_trans, e_rot, _ = self._read_out()[1]
        return e_trans, e_rot

    def max_overlap_ratio(self) -> float:
        """max over contacts of (r_i + r_j - l) / min(r_i, r_j), real radii; walls (r - l)/r."""
        return self.observe()["max_overlap_ratio"]

    def contacts(self) -> np.ndarray:
        """(k, 2) touching pairs by contact radii, sorted: (i, j), i < j, or (i, -1 - w) for wall w."""
        if not self._primed:
            self.prime()
        pairs = np.empty((self.m * (self.opts.max_neighbours + max(self.n_walls, 1)), 2), dtype=np.int32)
        pairs = pairs[:self._collect_contacts(pairs)]
        return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]

    def contact_forces(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every touching contact with its force: (pairs (k, 2) as contacts(), forces (k, dim) on the
        first element from the second or the wall, N (2-D: per unit thickness, as the engine's),
        points (k, dim), m).

        The force the next force pass would apply with the Mindlin history as it stands (the
        dashpots at the current velocities included).
        """
        pairs = self.contacts()
        forces, points = np.zeros((len(pairs), self.dim), self.np_real), np.zeros((len(pairs), self.dim), self.np_real)
        if len(pairs):
            self._contact_forces(pairs, forces, points)
        forces, points = forces.astype(np.float64), points.astype(np.float64)
        return pairs, forces, points

    def neighbour_lists(self) -> list[list[int]]:
        """Each element's neighbour list, in list order (for tests against brute force)."""
        nbr = self.live(self.nbr)
        return [[int(j) for j in nbr[s:s + c]] for s, c in self._list_slots()]

    def neighbour_histories(self) -> list[np.ndarray]:
        """Each element's tangential histories ((count, dim), m), in the order of neighbour_lists(),
        each pair's read from its canonical slot (the lower element's, grid.py)."""
        hist, nbr = self.live(self.hist).astype(np.float64), self.live(self.nbr)
        slots = self._list_slots()
        out = []
        for i, (s, c) in enumerate(slots):
            row = hist[s:s + c].copy()
            for k, j in enumerate(nbr[s:s + c]):
                if j < i:
                    sj, cj = slots[j]
                    row[k] = hist[sj + int(np.flatnonzero(nbr[sj:sj + cj] == i)[0])]
            out.append(row)
        return out

    def _list_slots(self) -> list[tuple[int, int]]:
        """(first slot, count) of each element's packed list."""
        return [(int(s), int(c)) for s, c in zip(self.live(self.nbr_start), self.live(self.nbr_count))]

    def neighbour_pairs(self) -> set[tuple[int, int]]:
        """The neighbour list as a set of (i, j), i < j (every pair is listed on both sides)."""
        return {(i, j) for i, row in enumerate(self.neighbour_lists()) for j in row if j > i}

    def wall_pairs(self) -> set[tuple[int, int]]:
        """The wall list as a set of (element, wall) (for tests against brute force)."""
        cnt = self.live(self.wall_count)
        nbr = self.live(self.wall_nbr)
        return {(i, int(nbr[i, k])) for i in range(self.m) for k in range(cnt[i])}

    @property
    def orientation_key(self) -> str:
        """The key of the orientations in state(): cluster_angle (2-D), cluster_orientation (3-D)."""
        return "cluster_angle" if self.dim == 2 else "cluster_orientation"

    def state(self) -> dict:
        """Cluster and element state as NumPy arrays (float64), SI units: cluster_position,
        cluster_angle (2-D, rad) or cluster_orientation (3-D, unit quaternions (w, x, y, z) body
        -> world), cluster_velocity, cluster_omega (3-D: world 3-vectors), element_position,
        element_coat."""
        return self._read_out()[0]

    def observe(self, prime: bool = True) -> dict:
        """state() with the kinetic energies (kinetic_energy_trans, kinetic_energy_rot, J) and
        max_overlap_ratio (1), from one launch: what a measurement reads. Primes the world first
        (the overlap needs the lists) unless `prime` is False, when the overlap is meaningless
        until it is primed."""
        if prime and not self._primed:
            self.prime()
        st, (e_trans, e_rot, overlap) = self._read_out()
        return dict(st, kinetic_energy_trans=e_trans, kinetic_energy_rot=e_rot, max_overlap_ratio=overlap)

    def _read_out(self) -> tuple[dict, tuple[float, float, float]]:
        """The state (as state() returns it) and the _observe kernel's three scalars."""
        cols = state_columns(self.dim)
        clusters = np.empty((self.n, cols["omega"].stop), self.np_real)
        elements = np.empty((self.m, self.dim + 1), self.np_real)
        scalars = np.zeros(3, self.np_real)
        self._observe(clusters, elements, scalars)
        clusters, elements = clusters.astype(np.float64), elements.astype(np.float64)
        omega = clusters[:, cols["omega"]]
        return {
            "cluster_position": np.ascontiguousarray(clusters[:, cols["position"]]),
            "cluster_angle" if self.dim == 2 else "cluster_orientation":
                np.ascontiguousarray(clusters[:, cols["orientation"]].squeeze(axis=1) if self.dim == 2
                                     else clusters[:, cols["orientation"]]),
            "cluster_velocity": np.ascontiguousarray(clusters[:, cols["velocity"]]),
            "cluster_omega": np.ascontiguousarray(omega[:, 0] if self.dim == 2 else omega),
            "element_position": np.ascontiguousarray(elements[:, :self.dim]),
            "element_coat": np.ascontiguousarray(elements[:, self.dim]),
        }, tuple(float(v) for v in scalars)

    # ------------------------------------------------------------------ checkpoints
    _CHECKPOINT_FIELDS = ("x", "theta", "v", "omega", "acc", "alpha", "v_pred", "w_pred", "coat", "dt", "gravity",
                          "lam_prev", "ramp_prev", "stab_damp", "stab_spring",
                          "touch_el", "guard_el", "pos_build", "nbr_count", "nbr_start", "nbr", "hist",
                          "wall_count", "wall_nbr", "wall_hist", "rebuild_needed", "rebuild_count")

    def _checkpoint_fields(self) -> tuple:
        """The fields a checkpoint carries: 3-D adds the angular momenta (the world inverse
        inertia follows from the orientations when the elements are placed)."""
        return self._CHECKPOINT_FIELDS + (("ang_mom",) if self.dim == 3 else ())

    def checkpoint(self) -> dict:
        """Everything the integrator carries between steps (with the contact history), as arrays.

        Restoring it continues the run exactly (bit-identical on one thread). The fields' live
        parts only: a checkpoint does not depend on the capacities the world was allocated in.
        """
        if not self._primed:
            self.prime()
        data = {f"world_{k}": self.live(getattr(self, k)) for k in self._checkpoint_fields()}
        data.update(world_contact_total=np.array(self.contact_total, dtype=np.int64),   # (host totals)
                    world_guarded_total=np.array(self.guarded_total, dtype=np.int64),
                    world_demand_pending=self.demand_pending.copy(),
                    world_layout=np.array(CHECKPOINT_LAYOUT))
        return data

    def restore(self, data: dict) -> None:
        """Load a `checkpoint()`; the next step continues where it was taken."""
        layout = int(data["world_layout"]) if "world_layout" in data else 1
        if layout != CHECKPOINT_LAYOUT:
            raise ValueError(f"the checkpoint has engine layout {layout}; this engine reads layout "
                             f"{CHECKPOINT_LAYOUT} (start the run again without --resume)")
        for k in self._checkpoint_fields() + ("contact_total", "guarded_total"):
            if f"world_{k}" not in data:
                raise KeyError(f"world_{k}")
        for k in self._checkpoint_fields():
            self.store_live(getattr(self, k), np.asarray(data[f"world_{k}"]))
        self.contact_total = int(data["world_contact_total"])
        self.guarded_total = int(data["world_guarded_total"])
        self.demand_pending = np.asarray(data.get("world_demand_pending", np.zeros(2)), dtype=np.float64)
        if self._history:
            self._exact_copies()
        self._copies_stale = False
        self._place_elements()
        self._primed = True
