"""Load and validate ``params.yaml`` into frozen, typed objects.

Every section is a pydantic model that forbids unknown keys and requires every key,
so a typo, a missing entry, a wrong type or an out-of-range value fails at load time
with :class:`ConfigError` naming the key and the offending value.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError, model_validator

from paperlib.quad import GRAVITY, Vehicle

# Strict: a YAML ``true`` or ``"1"`` is not a number (ints are still accepted as floats).
Float = Annotated[float, Strict()]
PosFloat = Annotated[float, Field(gt=0), Strict()]
NonNegFloat = Annotated[float, Field(ge=0), Strict()]
Vec3 = tuple[Float, Float, Float]
PosVec3 = tuple[PosFloat, PosFloat, PosFloat]
NonNegVec3 = tuple[NonNegFloat, NonNegFloat, NonNegFloat]


class ConfigError(ValueError):
    """``params.yaml`` (or a section of it) is invalid; the message names key and value."""


class _Section(BaseModel):
    # allow_inf_nan=False: a YAML .inf or .nan is refused (a nan mass failed ``gt=0``,
    # but an infinite learning rate or time limit loaded).
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False, allow_inf_nan=False)


class VehicleParams(_Section):
    """Quadrotor parameters (paper Sec. III-A vehicle, see README for sources)."""

    mass_kg: PosFloat
    thrust_min_N: NonNegFloat
    thrust_max_N: PosFloat
    inertia_kgm2: PosVec3
    drag_per_s: NonNegVec3
    omega_max_rad_s: PosVec3
    torque_max_Nm: PosVec3

    @model_validator(mode="after")
    def _thrust(self) -> VehicleParams:
        if self.thrust_min_N >= self.thrust_max_N:
            raise ValueError(
                f"thrust_min_N ({self.thrust_min_N}) must be below "
                f"thrust_max_N ({self.thrust_max_N})"
            )
        if self.thrust_max_N <= self.mass_kg * GRAVITY:
            raise ValueError(
                f"thrust_max_N ({self.thrust_max_N}) cannot lift mass_kg ({self.mass_kg}): "
                f"hover needs {self.mass_kg * GRAVITY:.3f} N"
            )
        return self

    def to_vehicle(self) -> Vehicle:
        return Vehicle(**self.model_dump())


class BoxParams(_Section):
    """Axis-aligned flight box (m, world frame) for task sampling and waypoint checks."""

    min_m: Vec3
    max_m: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> BoxParams:
        for axis, lo, hi in zip("xyz", self.min_m, self.max_m, strict=True):
            if lo >= hi:
                raise ValueError(f"box {axis}: min_m ({lo}) must be below max_m ({hi})")
        return self


class SimParams(_Section):
    """Closed-loop simulator (paper Sec. III-B)."""

    dt_s: PosFloat
    control_period_s: PosFloat
    rate_gain_per_s: PosVec3
    thrust_tau_s: NonNegFloat
    delay_s: NonNegFloat
    arrival_radius_m: PosFloat

    @model_validator(mode="after")
    def _multiples(self) -> SimParams:
        for name in ("control_period_s", "delay_s"):
            val = getattr(self, name)
            n = val / self.dt_s
            if abs(n - round(n)) > 1e-6 or (name == "control_period_s" and round(n) < 1):
                raise ValueError(f"{name} ({val}) must be a whole multiple of dt_s ({self.dt_s})")
        return self

    def with_delay(self, delay_s: float) -> SimParams:
        """These settings with another observation delay, validated (a multiple of dt_s)."""
        return SimParams.model_validate({**self.model_dump(), "delay_s": delay_s})


class PlannerParams(_Section):
    """Time-optimal planner (paper Sec. II-B; Foehn et al. 2021)."""

    nodes_per_m: PosFloat
    nodes_min: Annotated[int, Field(ge=4)]
    nodes_max: Annotated[int, Field(ge=4)]
    nodes_step: Annotated[int, Field(ge=1)]
    rk4_substeps: Annotated[int, Field(ge=1)]
    max_iter: Annotated[int, Field(ge=1)]
    tol: PosFloat
    max_cpu_s: PosFloat
    linear_solver: str
    yaw_rate_max_rad_s: NonNegFloat
    codegen: bool
    codegen_flags: str
    validate_tol_m: PosFloat

    @model_validator(mode="after")
    def _nodes(self) -> PlannerParams:
        if self.nodes_min > self.nodes_max:
            raise ValueError(
                f"nodes_min ({self.nodes_min}) must not exceed nodes_max ({self.nodes_max})"
            )
        return self


class DatasetParams(_Section):
    """CPC dataset generation and state-control pairs (paper Sec. II-C, eqs. 6-7)."""

    n_tasks: Annotated[int, Field(ge=1)]  #: two-waypoint tasks to plan
    #: the plans pass wp1 within this (<= d_tol_m: the net learns a margin to the task's), m
    d_tol_m: PosFloat
    min_leg_m: NonNegFloat  #: every leg (start-wp1, wp1-wp2) at least this long, m
    shard_size: Annotated[int, Field(ge=1)]  #: task indices per shard (one Dask task each)
    n_workers: Annotated[int, Field(ge=0)]  #: local worker processes; 0 = one per CPU core
    scheduler_address: str  #: existing Dask scheduler ("tcp://host:port"); "" = local cluster
    delay_s: NonNegFloat  #: observation delay d of the pairs, s (whole multiple of the period)
    hover_tail_s: NonNegFloat  #: hover appended after t_f so the net learns to hold it, s
    val_fraction: Annotated[float, Field(ge=0, lt=1)]  #: share of trajectories for validation
    #: desired headings at wp1 and wp2 uniform in +-this (paper eq. cpc:yaw); 0: none, deg
    heading_range_deg: Annotated[float, Field(ge=0, le=180), Strict()]
    #: w of the body-rate cost w * integral |omega|^2 dt the training plans add to their
    #: time (0: pure minimum time, whose rates chatter on singular arcs; README: Dataset)
    rate_cost_s2: NonNegFloat
    #: w of a cost w * integral omega_z^2 dt on the yaw rate alone, on top of rate_cost_s2:
    #: the smoothest turn to the desired headings, for under 0.1 % of time (README: Headings)
    yaw_rate_cost_s2: NonNegFloat
    #: with headings: the heading also held within heading_hold_deg at this many nodes on
    #: either side of the wp1 pass (0: at the pass alone, paper eq. cpc:yaw; README: Headings)
    heading_hold_nodes: Annotated[int, Field(ge=0)]
    heading_hold_deg: PosFloat  #: the tolerance of that hold, deg
    #: what the net learns to command: "state", the plan's body rate and thrust at t + dt
    #: (paper eq. 7); "rate_loop", the commands under which the simulator's body-rate loop
    #: replays the plan (README: Dataset)
    targets: Literal["state", "rate_loop"]


class TrainParams(_Section):
    """WN&CNet architecture and training (paper Sec. II-D)."""

    hidden: tuple[Annotated[int, Field(ge=1)], ...]  #: hidden layer widths
    activation: Literal["softplus", "relu", "tanh"]
    epochs: Annotated[int, Field(ge=1)]  #: at most this many passes over the pairs
    batch_size: Annotated[int, Field(ge=1)]
    lr: PosFloat  #: Adam learning rate at the start
    lr_factor: Annotated[float, Field(gt=0, lt=1)]  #: LR factor on a validation plateau
    lr_patience: Annotated[int, Field(ge=0)]  #: epochs without improvement before the LR drops
    patience: Annotated[int, Field(ge=1)]  #: early stop after this many epochs without gain
    weight_decay: NonNegFloat
    input_noise: NonNegFloat  #: std of noise on normalised inputs during training
    symmetry_augment: bool  #: train on all 8 x-y symmetries of each pair (policy.symmetry)
    device: Literal["auto", "cpu", "cuda"]  #: "auto": CUDA when present
    pass_radius_m: PosFloat  #: wp1 counts as passed after a closest approach this close, m
    switch_after_pass: bool  #: once wp1 is passed the first target input is wp2 (policy.passing)
    waypoint_window_s: PosFloat  #: pairs this close in time before wp1 or the end, s ...
    waypoint_weight: Annotated[int, Field(ge=1)]  #: ... weigh this many times (1: unweighted)


class DaggerParams(_Section):
    """The ``dagger`` stage: the planner relabels states the net visits (Ross et al. 2011)."""

    rounds: Annotated[int, Field(ge=0)]  #: relabel-and-retrain rounds (0: the net of ``train``)
    n_tasks: Annotated[int, Field(ge=1)]  #: dataset tasks flown per round (the first ones)
    states_per_task: Annotated[int, Field(ge=1)]  #: visited states planned from, per flight
    horizon_s: PosFloat  #: pairs kept from each new plan: its first this many seconds, s
    t_max_s: PosFloat  #: time limit of the flights that visit the states, s
    epochs: Annotated[int, Field(ge=1)]  #: at most this many fine-tuning epochs per round
    lr: PosFloat  #: Adam learning rate of the fine-tuning


class SimCompareParams(_Section):
    """1000 held-out two-waypoint tasks: planner vs closed-loop WN&CNet (paper Sec. III-B)."""

    n_tasks: Annotated[int, Field(ge=1)]
    task_seed: Annotated[int, Field(ge=0)]  #: seed of the held-out tasks (not the training seed)
    t_max_s: PosFloat  #: a flight that has not arrived by then has failed
    success_wp1_radius_m: PosFloat  #: success: arrived and passed wp1 within this distance
    n_plot: Annotated[int, Field(ge=1)]  #: flights drawn in the 3-D figure


class DelaySweepParams(_Section):
    """One task flown with several simulated delays against the net's training delay."""

    delays_s: tuple[NonNegFloat, ...]  #: simulated observation delays (multiples of sim.dt_s)
    t_max_s: PosFloat


class MincoParams(_Section):
    """Time-optimal MINCO through fixed waypoints (Wang et al. 2022; paper Sec. II-E)."""

    rho: PosFloat  #: time weight rho of the cost rho*T + energy + penalties, 1/s
    v_max_m_s: PosFloat  #: speed bound |v| <= v_max, m/s
    tilt_max_rad: Annotated[float, Field(gt=0, lt=3.1416)]  #: tilt bound, rad
    tilt_rate_max_rad_s: PosFloat  #: bound on sqrt(omega_x^2 + omega_y^2), rad/s
    thrust_margin_N: NonNegFloat  #: thrust kept in [T_min + margin, T_max - margin], N
    w_speed: NonNegFloat  #: weight of the cubic speed violation (0 disables)
    w_thrust: NonNegFloat  #: weight of the cubic thrust violation (0 disables)
    w_tilt: NonNegFloat  #: weight of the cubic tilt violation (0 disables)
    w_rate: NonNegFloat  #: weight of the cubic tilt-rate violation (0 disables)
    pieces_per_segment: Annotated[int, Field(ge=1)]  #: pieces between fixed points (n-1 free)
    samples_per_piece: Annotated[int, Field(ge=1)]  #: trapezoid intervals per piece
    init_speed_m_s: PosFloat  #: initial durations = piece length / this, m/s
    max_iter: Annotated[int, Field(ge=1)]  #: L-BFGS iteration cap
    gtol: PosFloat  #: L-BFGS projected-gradient tolerance
    ftol: PosFloat  #: L-BFGS relative cost-decrease tolerance
    #: cost evaluation: numpy (banded reference) | casadi (one SX function, paperlib.minco.symbolic)
    #: | compiled (that function in C)
    backend: Literal["numpy", "casadi", "compiled"]


class TrackingParams(_Section):
    """Flatness-based tracking controller (Faessler et al. 2017; paper Sec. III-A)."""

    kp_per_s2: PosVec3  #: position gain (x, y, z), 1/s^2
    kv_per_s: PosVec3  #: velocity gain (x, y, z), 1/s
    k_att_per_s: PosVec3  #: attitude-error to body-rate gain (x, y, z), 1/s
    predict_delay: bool  #: predict the delayed observation forward with the past commands
    delay_s: NonNegFloat  #: observation delay the predictor compensates, s


class HoldParams(_Section):
    """Terminal hover hold (:mod:`paperlib.control.hold`) and the hover check of the metrics."""

    enabled: bool  #: the flatness controller takes the final hover from the net
    radius_m: PosFloat  #: hand over within this distance of the final waypoint, m
    pass_radius_m: PosFloat  #: ... once the waypoint before it was passed within this, m
    speed_m_s: PosFloat  #: ... or, that waypoint missed, once slower than this, m/s
    check_s: PosFloat  #: a flight holds the hover if it stays near wp2 this long after arrival, s
    check_radius_m: PosFloat  #: ... within this distance, m
    #: peak yaw rate of the hold's turn to a desired final heading, share of the bound
    yaw_rate_share: Annotated[float, Field(gt=0, le=1), Strict()]
    #: when to hand over: "radius" (the rule above) or "overshoot" (where the net's own
    #: closed loop is predicted to overshoot the final waypoint by more than overshoot_m)
    handover: Literal["radius", "overshoot"]
    overshoot_m: PosFloat  #: "overshoot": largest predicted distance after the arrival, m
    predict_s: PosFloat  #: "overshoot": prediction length, s
    predict_every: Annotated[int, Field(ge=1), Strict()]  #: "overshoot": one per n steps, over n
    #: a first approach that misses wp1 is flown to rest at wp1 (:mod:`paperlib.control.recovery`)
    recover: bool
    recover_miss_m: PosFloat  #: ... an approach closer than this (beyond the net's pass radius), m
    recover_recede_m: PosFloat  #: ... once the vehicle is this much farther than it, m
    recover_done_m: PosFloat  #: ... back to the net within this distance of wp1, m
    recover_exit_m_s: NonNegFloat  #: ... passing wp1 towards wp2 at this speed (0: to rest), m/s


class TransitionParams(_Section):
    """MINCO transition phase between two WN&CNet flights (paper Sec. II-E, Fig. minco sketch)."""

    v_in_m_s: PosFloat  #: speed criterion: enter when the speed drops below this, m/s
    v_out_m_s: PosFloat  #: speed criterion: exit where the predicted speed exceeds this, m/s
    a_in_m_s2: PosFloat  #: acceleration criterion: enter when |a| drops below this, m/s^2
    a_out_m_s2: PosFloat  #: acceleration criterion: exit where the predicted |a| exceeds it, m/s^2
    opposite_by: Literal["acceleration", "speed"]  #: criterion of 'opposite' turns (README)
    pass_radius_m: PosFloat  #: the pair's first waypoint counts as passed within this distance, m
    rollout_t_max_s: PosFloat  #: length of the net rollout from hover that predicts p_out, s
    min_leg_s: PosFloat  #: the net flies at least this long after a hand-back before re-entering, s
    minco_max_iter: Annotated[int, Field(ge=1)]  #: L-BFGS cap of the online MINCO (bounds T_p)
    minco_rho: PosFloat  #: time weight rho of the transition segments (minco.rho elsewhere), 1/s
    minco_pieces_per_segment: Annotated[int, Field(ge=1)]  #: ... and their pieces per segment
    #: ... and their cost evaluation (as minco.backend)
    minco_backend: Literal["numpy", "casadi", "compiled"]


class MultiWaypointParams(_Section):
    """The ``multi_waypoint`` stage: paper Tables I-III and the flower (Sec. III-C, III-D)."""

    t_max_s: PosFloat  #: time limit of a 7-waypoint flight, s
    run_cpc: bool  #: plan the CPC benchmark (multi-phase + warm CPC); false skips it
    moving_laps: Annotated[int, Field(ge=1)]  #: passes start -> moving wp -> end (back and forth)
    moving_dwell_s: NonNegFloat  #: hover at an endpoint after arrival before the next pass, s
    moving_t_max_s: PosFloat  #: time limit of one moving-waypoint flight (all laps), s
    flower_t_max_s: PosFloat  #: time limit of the flower flight, s
    pass_check_m: PosFloat  #: a waypoint counts as passed within this distance (E_max check), m
    flower_min_speed_m_s: PosFloat  #: 'no hover': speed from first to last petal stays above, m/s


class HeadingParams(_Section):
    """The ``heading`` stage: WN&CNets with heading constraints (paper Sec. III-E)."""

    n_tasks: Annotated[int, Field(ge=1)]  #: heading-constrained dataset tasks
    d_tol_m: PosFloat  #: pass tolerance of the heading dataset's plans (its dataset.d_tol_m), m
    heading_range_deg: Annotated[float, Field(gt=0, le=180), Strict()]  #: headings in +-this
    yaw_rate_max_rad_s: NonNegFloat  #: planner's yaw-rate bound for these tasks (<= vehicle's)
    nodes_step: Annotated[int, Field(ge=1)]  #: node-count rounding for these tasks (solvers)
    eval_n_tasks: Annotated[int, Field(ge=1)]  #: held-out heading tasks, planned and flown
    task_seed: Annotated[int, Field(ge=0)]  #: seed of the held-out tasks (not the dataset's)
    t_max_s: PosFloat  #: a flight not arrived by then has failed, s
    settle_s: PosFloat  #: the final heading is read this long after the arrival, s
    success_wp1_radius_m: PosFloat  #: success: arrive and pass wp1 within this distance, m
    success_wp1_heading_deg: PosFloat  #: ... with the wp1 heading error below this, deg
    success_wp2_heading_deg: PosFloat  #: ... and the final heading error below this, deg
    paper_start_m: Vec3  #: the paper's flight (Fig. exp5): start, m
    paper_wp1_m: Vec3  #: first waypoint, passed with heading paper_headings_deg[0], m
    paper_wp2_m: Vec3  #: final waypoint, hover with heading paper_headings_deg[1], m
    paper_headings_deg: tuple[Float, Float]  #: desired headings (paper: -60 and 0), deg
    dagger_rounds: Annotated[int, Field(ge=0)]  #: DAgger rounds for the heading net (0: none)
    dagger_n_tasks: Annotated[int, Field(ge=1)]  #: heading dataset tasks flown per round
    dagger_max_iter: Annotated[int, Field(ge=1)]  #: IPOPT iteration cap of the relabelling plans
    free_pairs: bool  #: also train on the free-heading net's pairs (zero heading errors)
    own_pairs_repeat: Annotated[int, Field(ge=1)]  #: with free_pairs: heading pairs this many times
    #: the heading training plans' yaw-rate cost (their dataset.yaw_rate_cost_s2), s^2/rad^2
    yaw_rate_cost_s2: NonNegFloat
    #: the heading training plans' heading hold around wp1 (their dataset.heading_hold_*)
    heading_hold_nodes: Annotated[int, Field(ge=0)]
    heading_hold_deg: PosFloat  #: its tolerance, deg


class Params(_Section):
    """The whole ``params.yaml``."""

    seed: Annotated[int, Field(ge=0)]
    d_tol_m: PosFloat
    vehicle: VehicleParams
    box: BoxParams
    sim: SimParams
    planner: PlannerParams
    dataset: DatasetParams
    train: TrainParams
    dagger: DaggerParams
    sim_compare: SimCompareParams
    delay_sweep: DelaySweepParams
    minco: MincoParams
    tracking: TrackingParams
    hold: HoldParams
    transition: TransitionParams
    multi_waypoint: MultiWaypointParams
    heading: HeadingParams

    @model_validator(mode="after")
    def _pair_delay(self) -> Params:
        n = self.dataset.delay_s / self.sim.control_period_s
        if abs(n - round(n)) > 1e-6:
            raise ValueError(
                f"dataset.delay_s ({self.dataset.delay_s}) must be a whole multiple of "
                f"sim.control_period_s ({self.sim.control_period_s})"
            )
        return self


def _format(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "<root>"
        val = e.get("input")
        msg = e["msg"].removeprefix("Value error, ")
        if not e["loc"]:  # a cross-section check: its message names the keys itself
            lines.append(msg)
        elif e["type"] == "missing":
            lines.append(f"{key}: missing key")
        elif e["type"] == "extra_forbidden":
            lines.append(f"{key}: unknown key (value {val!r})")
        else:
            lines.append(f"{key}: {msg} (got {val!r})")
    return "; ".join(lines)


def parse(data: Any, source: str = "params") -> Params:
    """Validate a parsed mapping into :class:`Params`; raise :class:`ConfigError`."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping at top level, got {type(data).__name__}")
    try:
        return Params.model_validate(data)
    except ValidationError as err:
        raise ConfigError(f"{source}: {_format(err)}") from None


def load(path: str | Path = "params.yaml") -> Params:
    """Read and validate a ``params.yaml`` file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from None
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err}") from None
    return parse(data, str(path))
