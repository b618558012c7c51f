"""Robot description: flexible links, the arm, DC motors (docs/method.md §1).

Units are SI throughout: metres, kilograms, seconds, radians, newton-metres.
Coordinates z = [theta_1..theta_n, delta_11..delta_1N1, ..., delta_n1..delta_nNn]: joint
angles (relative) then modal tip deflections link by link; state X = [z, zdot].
"""
from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from . import _core
from . import _validate as V

__all__ = ["Link", "Arm", "Motor", "Simulation", "StateJacobians", "MODE_SHAPES"]

#: Mode shapes of a flexible link: "clamped-free" (the bare link clamped at its hub, the
#: paper's) or "clamped-mass" (clamped at its hub and carrying at its tip the outboard arm
#: as a rigid body: Arm.shape_tip_bodies).
MODE_SHAPES = ("clamped-free", "clamped-mass")


@dataclass(frozen=True)
class Link:
    """One flexible link with its joint hub.

    length [m], mass_per_length [kg/m], EI [N m^2], modes: number of assumed modes
    (0 = rigid link), hub_mass [kg] and hub_inertia [kg m^2] of the actuator at the joint,
    damping_ratio: modal damping ratio (dimensionless), mode_shapes: "clamped-free" (the
    paper's) or "clamped-mass" (the link clamped at its hub with the outboard arm as a rigid
    body at its tip, Arm.shape_tip_bodies: the first mode is then close to the arm's own,
    and fewer modes reach the same frequencies; docs/method.md §1.1).
    """

    length: float
    mass_per_length: float
    EI: float
    modes: int = 1
    hub_mass: float = 0.0
    hub_inertia: float = 0.0
    damping_ratio: float = 0.0
    mode_shapes: str = "clamped-free"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "length", V.positive(self.length, "length"))
        set_(self, "mass_per_length", V.positive(self.mass_per_length, "mass_per_length"))
        set_(self, "EI", V.positive(self.EI, "EI"))
        set_(self, "modes", V.integer(self.modes, "modes", 0, _core.MAX_MODES_PER_LINK))
        set_(self, "hub_mass", V.non_negative(self.hub_mass, "hub_mass"))
        set_(self, "hub_inertia", V.non_negative(self.hub_inertia, "hub_inertia"))
        set_(self, "damping_ratio", V.non_negative(self.damping_ratio, "damping_ratio"))
        if self.mode_shapes not in MODE_SHAPES:
            raise ValueError(f"mode_shapes must be one of {', '.join(MODE_SHAPES)}, got {self.mode_shapes!r}")

    @property
    def mass(self) -> float:
        """Link mass mu L [kg]."""
        return self.mass_per_length * self.length


@dataclass(frozen=True)
class Motor:
    """DC motor with a linear torque-speed characteristic (paper eq. 40).

    stall_torque K1 [N m], no_load_speed [rad/s]; K2 = K1 / no_load_speed [N m s/rad].
    Torque bounds at joint speed qdot: -K1 - K2 qdot <= T <= K1 - K2 qdot.
    no_load_speed = inf gives K2 = 0: a pure stall-torque bound |T| <= K1 at every speed.
    """

    stall_torque: float
    no_load_speed: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "stall_torque", V.positive(self.stall_torque, "stall_torque"))
        object.__setattr__(self, "no_load_speed", V.positive_or_inf(self.no_load_speed, "no_load_speed"))

    @property
    def K1(self) -> float:
        """Stall torque [N m]."""
        return self.stall_torque

    @property
    def K2(self) -> float:
        """Slope of the torque-speed line [N m s/rad] (0 for an infinite no-load speed)."""
        return self.stall_torque / self.no_load_speed  # K1 / inf = 0.0

    def torque_bounds(self, qdot: Any) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) torque bounds [N m] at joint speeds qdot [rad/s]."""
        q = V.array(qdot, "qdot", (None,) * np.ndim(qdot)).reshape(np.shape(qdot))
        return -self.K1 - self.K2 * q, self.K1 - self.K2 * q


@dataclass
class StateJacobians:
    """f = X' and its exact derivatives: fX [2n1 x 2n1], fT [2n1 x n], fm, fI [2n1]."""

    f: np.ndarray
    fX: np.ndarray
    fT: np.ndarray
    fm: np.ndarray
    fI: np.ndarray

    def __repr__(self) -> str:
        return (f"StateJacobians(f={np.shape(self.f)}, fX={np.shape(self.fX)}, fT={np.shape(self.fT)}, "
                f"fm={np.shape(self.fm)}, fI={np.shape(self.fI)})")


@dataclass
class Simulation:
    """A continuous simulation: t [s] (K,), states (K, 2 n1), tip_path (K, 2) [m],
    rigid_tip_path (K, 2) [m] (tip of the rigid pose with the same joint angles), and
    integrator statistics (steps, rejected, evaluations)."""

    t: np.ndarray
    states: np.ndarray
    tip_path: np.ndarray
    rigid_tip_path: np.ndarray
    stats: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        # Shapes, not the samples (a simulation holds up to SIMULATION_OUTPUT_LIMIT bytes).
        span = f"{self.t[0]:.6g} to {self.t[-1]:.6g} s" if np.size(self.t) else "empty"
        return (f"Simulation(t={np.shape(self.t)} ({span}), states={np.shape(self.states)}, "
                f"tip_path={np.shape(self.tip_path)}, stats={self.stats})")

    @property
    def tip_deflection(self) -> np.ndarray:
        """|p_tip - p_tip,rigid| along the motion [m]."""
        return np.linalg.norm(self.tip_path - self.rigid_tip_path, axis=1)


#: Largest simulation output [bytes] Arm.simulate accepts (times, states, tip paths).
SIMULATION_OUTPUT_LIMIT = 4 * 2**30


class Arm:
    """A planar arm of flexible links (immutable).

    links: sequence of Link; tip_mass m_e [kg] and tip_inertia I_e [kg m^2] of the end
    effector; gravity: (g_x, g_y) [m/s^2] in the plane of motion (default zero: horizontal arm).
    """

    def __init__(self, links: Sequence[Link], tip_mass: float = 0.0, tip_inertia: float = 0.0,
                 gravity: Sequence[float] = (0.0, 0.0)) -> None:
        try:
            links = list(links)
        except TypeError:
            raise ValueError(f"links must be a sequence of flexdlcc.Link, got {type(links).__name__}") from None
        if not links:
            raise ValueError("links must hold at least one Link")
        for i, l in enumerate(links):
            if not isinstance(l, Link):
                raise ValueError(f"links[{i}] must be a flexdlcc.Link, got {type(l).__name__}")
        self._links = tuple(links)
        self._tip_mass = V.non_negative(tip_mass, "tip_mass")
        self._tip_inertia = V.non_negative(tip_inertia, "tip_inertia")
        self._gravity = V.array(gravity, "gravity", (2,))
        bodies = self.shape_tip_bodies()
        self._core = _core.ArmModel(_core.ArmParams(
            [_core.LinkParams(l.length, l.mass_per_length, l.EI, l.modes, l.hub_mass, l.hub_inertia, l.damping_ratio,
                              *body) for l, body in zip(links, bodies)], self._tip_mass, self._tip_inertia, self._gravity))
        for i in range(len(links)):
            c = self._core.link_constants(i)
            if not all(np.all(np.isfinite(np.asarray(v, dtype=float))) for v in c.values()):
                raise ValueError(f"links[{i}]: length/mass_per_length/EI out of range, its modal integrals "
                                 f"overflow double precision ({links[i]})")

    def shape_tip_bodies(self) -> list[tuple[float, float]]:
        """(mass [kg], inertia [kg m^2]) of the rigid body each link's mode shapes carry at its
        tip: (0, 0) for clamped-free links; for a clamped-mass link, everything outboard of it
        lumped at its tip: the mass of the outer hubs, links and end effector, with no
        rotary inertia (the next joint is free: it passes no moment, as in the free-joint
        frequencies; the next hub's rotor turns with the next link), and the end effector's
        inertia on the last link. The payload is not included: it is what the problem solves
        for, and the shapes stay a fixed basis."""
        out = []
        for i, l in enumerate(self._links):
            if l.mode_shapes == "clamped-free":
                out.append((0.0, 0.0))
                continue
            outer = self._links[i + 1:]
            mass = sum(o.hub_mass + o.mass for o in outer) + self._tip_mass
            inertia = 0.0 if outer else self._tip_inertia
            out.append((float(mass), float(inertia)))
        return out

    def __reduce__(self) -> tuple:
        # Pickled by its parameters (the C++ model is rebuilt), so that problems reach the
        # worker processes of SolverOptions.starts and of a sweep.
        return (Arm, (self._links, self._tip_mass, self._tip_inertia, tuple(float(g) for g in self._gravity)))

    # ---- description -------------------------------------------------------------------
    @property
    def links(self) -> tuple[Link, ...]:
        return self._links

    @property
    def tip_mass(self) -> float:
        """End-effector mass m_e [kg]."""
        return self._tip_mass

    @property
    def tip_inertia(self) -> float:
        """End-effector inertia I_e [kg m^2]."""
        return self._tip_inertia

    @property
    def gravity(self) -> np.ndarray:
        """Gravity vector [m/s^2]."""
        return self._gravity.copy()

    @property
    def n_links(self) -> int:
        return self._core.n_links

    @property
    def n_coordinates(self) -> int:
        """n_1 = n + sum N_i generalised coordinates."""
        return self._core.n_coordinates

    @property
    def n_state(self) -> int:
        """2 n_1."""
        return self._core.n_state

    @property
    def core(self) -> Any:
        """The C++ model (flexdlcc._core.ArmModel)."""
        return self._core

    def to_dict(self) -> dict:
        """Plain-data description (JSON-serialisable)."""
        return {"links": [asdict(l) for l in self._links], "tip_mass": self._tip_mass,
                "tip_inertia": self._tip_inertia, "gravity": self._gravity.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Arm":
        return cls([Link(**l) for l in d["links"]], d.get("tip_mass", 0.0), d.get("tip_inertia", 0.0),
                   d.get("gravity", (0.0, 0.0)))

    @property
    def flexible(self) -> bool:
        """Some link has elastic modes (n_coordinates > n_links)."""
        return self.n_coordinates > self.n_links

    @property
    def max_modes(self) -> int:
        """The most elastic modes of any link (0: a rigid arm)."""
        return max(l.modes for l in self._links)

    def with_modes(self, modes: Callable[[int], int] | int) -> "Arm":
        """The same arm with other mode counts on its flexible links: `modes` per link, or
        modes(N) for a link of N modes (capped at MAX_MODES_PER_LINK). Rigid links (0 modes)
        stay rigid."""
        count = modes if callable(modes) else (lambda n: modes)
        links = [dataclasses.replace(l, modes=min(max(int(count(l.modes)), 1), _core.MAX_MODES_PER_LINK))
                 if l.modes else l for l in self._links]
        return Arm(links, self._tip_mass, self._tip_inertia, self._gravity)

    def __repr__(self) -> str:
        return (f"Arm(n_links={self.n_links}, modes={[l.modes for l in self._links]}, "
                f"tip_mass={self._tip_mass}, gravity={self._gravity.tolist()})")

    def modal_peaks(self) -> np.ndarray:
        """Peak |phi_k(x)| along its link of each modal coordinate's shape, in coordinate order
        (n_coordinates - n_links values, each >= 1 since phi_k(L) = 1): the largest deflection
        [m] along the link per metre of the coordinate (its tip deflection). Clamped-free shapes
        peak at the tip (exactly 1); a clamped-mass shape whose heavy tip barely moves peaks
        inside the link (mode 2 of the hub arm: 106). Sampled at 2001 points per link."""
        if getattr(self, "_modal_peaks", None) is None:
            peaks = []
            for i, l in enumerate(self._links):
                x = np.linspace(0.0, l.length, 2001)
                for k in range(l.modes):
                    phi = np.asarray(self._core.mode_shape(i, k, x))[:, 0]
                    peaks.append(max(1.0, float(np.abs(phi).max())))
            self._modal_peaks = np.array(peaks, dtype=float)
        return self._modal_peaks.copy()

    def link_constants(self, i: int) -> dict:
        """Modal integrals of link i: mass, first/second moments, S_k, Sx_k, Mphi, K, mode
        frequencies omega [rad/s] (of the clamped link with its shape tip body,
        shape_tip_bodies; clamped-free: the bare link's), damping coefficients."""
        return self._core.link_constants(V.integer(i, "link index", 0, self.n_links - 1))

    # ---- argument checks ---------------------------------------------------------------
    def _z(self, z: Any, name: str = "z") -> np.ndarray:
        return V.array(z, name, (self.n_coordinates,))

    def _X(self, X: Any, name: str = "X") -> np.ndarray:
        return V.array(X, name, (self.n_state,))

    def _tau(self, tau: Any, name: str = "tau") -> np.ndarray:
        return V.array(tau, name, (self.n_links,))

    @staticmethod
    def _finite(result: Any, what: str, inputs: str) -> Any:
        if not np.all(np.isfinite(result)):
            raise ValueError(f"{what} overflows (non-finite result): {inputs} too large in magnitude")
        return result

    @staticmethod
    def _payload(payload_mass: float, payload_inertia: float) -> tuple[float, float]:
        return (V.non_negative(payload_mass, "payload_mass"),
                V.non_negative(payload_inertia, "payload_inertia"))

    # ---- dynamics ----------------------------------------------------------------------
    def mass_matrix(self, z: Any, payload_mass: float = 0.0, payload_inertia: float = 0.0) -> np.ndarray:
        """Mass matrix M(z) [SI, n1 x n1] with payload mass [kg] and inertia [kg m^2]."""
        return self._finite(_core.mass_matrix(self._core, self._z(z), *self._payload(payload_mass, payload_inertia)),
                            "mass_matrix", "z or the payload")

    def inverse_dynamics(self, z: Any, zdot: Any, zddot: Any, payload_mass: float = 0.0,
                         payload_inertia: float = 0.0) -> np.ndarray:
        """Generalised forces M z'' + c + K z + dV_g/dz + D z' (n1): joint torques [N m]
        first, then modal forces [N]."""
        return self._finite(_core.inverse_dynamics(self._core, self._z(z), self._z(zdot, "zdot"), self._z(zddot, "zddot"),
                                                        *self._payload(payload_mass, payload_inertia)),
                            "inverse_dynamics", "z, zdot, zddot or the payload")

    def static_stiffness(self, z: Any, payload_mass: float = 0.0, payload_inertia: float = 0.0) -> np.ndarray:
        """d(K z + dV_g/dz)/dz at z (n1 x n1), exact."""
        return self._finite(_core.static_stiffness(self._core, self._z(z), *self._payload(payload_mass, payload_inertia)),
                            "static_stiffness", "z or the payload")

    def state_derivative(self, X: Any, tau: Any, payload_mass: float = 0.0,
                         payload_inertia: float = 0.0) -> np.ndarray:
        """X' = f(X, tau, m_p, I_p) (2 n1); tau: joint torques [N m]."""
        return self._finite(_core.state_derivative(self._core, self._core.create_data(), self._X(X), self._tau(tau),
                                                        *self._payload(payload_mass, payload_inertia)),
                            "state_derivative", "X, tau or the payload")

    def state_derivative_jacobians(self, X: Any, tau: Any, payload_mass: float = 0.0,
                                   payload_inertia: float = 0.0) -> StateJacobians:
        """f and its exact Jacobians with respect to X, tau, m_p and I_p (AutoDiff)."""
        out = _core.state_derivative_jacobians(self._core, self._core.create_data(), self._X(X), self._tau(tau),
                                                    *self._payload(payload_mass, payload_inertia))
        for a in out:
            self._finite(a, "state_derivative_jacobians", "X, tau or the payload")
        return StateJacobians(*out)

    def kinetic_energy(self, X: Any, payload_mass: float = 0.0, payload_inertia: float = 0.0) -> float:
        """T [J]."""
        return self._finite(_core.kinetic_energy(self._core, self._X(X), *self._payload(payload_mass, payload_inertia)),
                            "kinetic_energy", "X or the payload")

    def potential_energy(self, z: Any, payload_mass: float = 0.0, payload_inertia: float = 0.0) -> float:
        """V = elastic + gravitational [J] (gravitational zero at the base)."""
        return self._finite(_core.potential_energy(self._core, self._z(z), *self._payload(payload_mass, payload_inertia)),
                            "potential_energy", "z or the payload")

    def energy(self, X: Any, payload_mass: float = 0.0, payload_inertia: float = 0.0) -> float:
        """Total mechanical energy T + V [J]."""
        X = self._X(X)
        return (self.kinetic_energy(X, payload_mass, payload_inertia)
                + self.potential_energy(X[: self.n_coordinates], payload_mass, payload_inertia))

    # ---- kinematics --------------------------------------------------------------------
    def tip_position(self, z: Any) -> np.ndarray:
        """End-effector position p_tip(z) [m] (2,)."""
        return _core.joint_positions(self._core, self._z(z))[-1]

    def joint_positions(self, z: Any) -> np.ndarray:
        """Positions of joints 1..n and the tip [m], shape (n+1, 2)."""
        return _core.joint_positions(self._core, self._z(z))

    def tip_jacobian(self, z: Any) -> np.ndarray:
        """dp_tip/dz (2 x n1)."""
        return _core.tip_jacobian(self._core, self._z(z))

    def tip_angle(self, z: Any) -> float:
        """End-effector orientation A_n + s_n [rad]."""
        return _core.tip_angle(self._core, self._z(z))

    def tip_deviation(self, z: Any) -> tuple[np.ndarray, np.ndarray]:
        """Tip deviation from the rigid pose d = p_tip(z) - p_tip(theta, 0) [m] and dd/dz (2 x n1)."""
        return _core.tip_deviation(self._core, self._z(z))

    def tip_paths(self, states: Any) -> tuple[np.ndarray, np.ndarray]:
        """(tip, rigid-pose tip) positions [m], each (K, 2), along states (K, 2 n1)."""
        return _core.tip_paths(self._core, V.array(states, "states", (None, self.n_state)))

    def link_shape(self, z: Any, samples_per_link: int = 21) -> np.ndarray:
        """Points along the deflected links [m], shape (n * samples_per_link, 2)."""
        return _core.link_shape(self._core, self._z(z), V.integer(samples_per_link, "samples_per_link", 2))

    # ---- linear analysis ---------------------------------------------------------------
    def natural_frequencies(self, z: Any, payload_mass: float = 0.0, payload_inertia: float = 0.0,
                            joints: str = "locked") -> tuple[np.ndarray, np.ndarray]:
        """Natural frequencies of the model linearised at rest at z: (Hz, rad/s), ascending.

        joints='locked': the joints held (modal coordinates only; sum N_i values);
        joints='free': all n1 coordinates free (zero-torque joints; the n rigid-body
        modes give zeros when gravity is off).
        """
        z = self._z(z)
        mp, Ip = self._payload(payload_mass, payload_inertia)
        M = self._finite(_core.mass_matrix(self._core, z, mp, Ip), "natural_frequencies", "z or the payload")
        K = self._finite(_core.static_stiffness(self._core, z, mp, Ip), "natural_frequencies", "z or the payload")
        K = 0.5 * (K + K.T)
        if joints == "locked":
            sel = slice(self.n_links, self.n_coordinates)
            M, K = M[sel, sel], K[sel, sel]
        elif joints != "free":
            raise ValueError(f"joints must be 'locked' or 'free', got {joints!r}")
        if M.shape[0] == 0:
            return np.zeros(0), np.zeros(0)
        from scipy.linalg import eigh
        lam = eigh(K, M, eigvals_only=True)
        w = np.sqrt(np.clip(lam, 0.0, None))
        return w / (2 * np.pi), w

    def max_natural_frequency(self, z: Any, payload_mass: float = 0.0, payload_inertia: float = 0.0) -> float:
        """Highest natural frequency with free joints [rad/s] (docs/method.md §2.3, step-size choice)."""
        return _core.max_natural_frequency(self._core, self._z(z), *self._payload(payload_mass, payload_inertia))

    # ---- time integration --------------------------------------------------------------
    def simulate(self, X0: Any, t: Any, tau: Any, payload_mass: float = 0.0, payload_inertia: float = 0.0,
                 torque: str = "hold", rtol: float = 1e-10, atol: float = 1e-12,
                 samples_per_interval: int = 1, motors: Sequence[Motor] | None = None) -> Simulation:
        """Integrate the continuous nonlinear model from X0 under a torque history.

        t: (K+1,) increasing time nodes [s]; tau: joint torques [N m], (K, n) held on each
        interval when torque='hold', or (K+1, n) linear between nodes when torque='linear'.
        Adaptive extrapolation integrator (order 14) with relative tolerance rtol and absolute
        tolerance atol, restarted at every node; samples_per_interval output points per
        interval. motors (one Motor per joint): the torque applied is the commanded one
        clipped to each motor's torque-speed line at the joint's speed, as a saturating DC
        motor delivers it (None: the command, whatever it is). Returns a Simulation.
        """
        if torque not in TORQUE_SHAPES:
            raise ValueError(f"torque must be 'hold' or 'linear', got {torque!r}")
        X0 = self._X(X0, "X0")
        t = V.array(t, "t", (None,))
        if t.size < 2:
            raise ValueError(f"t must have at least 2 time points, got {t.size}")
        K = t.size - 1
        rows = K + 1 if torque == "linear" else K
        try:
            tau = V.array(tau, "tau", (rows, self.n_links))
        except ValueError as exc:
            if "must have shape" not in str(exc):
                raise
            what = ("one row per node of t, linear between them" if torque == "linear"
                    else "one row per interval of t, held on it")
            raise ValueError(f"tau must have shape ({rows}, {self.n_links}) ({what}: t has {t.size} nodes, "
                             f"{K} intervals; one column per joint, {self.n_links} joints), "
                             f"got {np.asarray(tau).shape}") from None
        rtol = V.finite_scalar(rtol, "rtol")
        if not 1e-14 <= rtol < 1:
            raise ValueError(f"rtol must be in [1e-14, 1), got {rtol}")
        atol = V.positive(atol, "atol")
        mp, Ip = self._payload(payload_mass, payload_inertia)
        S = V.integer(samples_per_interval, "samples_per_interval", 1)
        # Output: times, states and two tip paths per sample, all float64.
        per_sample = 8 * (1 + X0.size + 4)
        if (K * S + 1) * per_sample > SIMULATION_OUTPUT_LIMIT:
            raise ValueError(f"samples_per_interval = {S} gives {K * S + 1} output samples over {K} intervals "
                             f"({(K * S + 1) * per_sample / 2**30:.3g} GiB of output); allowed: 1 to "
                             f"{max(1, (SIMULATION_OUTPUT_LIMIT // per_sample - 1) // K)} for this t "
                             f"(output up to {SIMULATION_OUTPUT_LIMIT / 2**30:g} GiB)")
        limits = {}
        if motors is not None:
            motors = list(motors)
            if len(motors) != self.n_links or not all(isinstance(mt, Motor) for mt in motors):
                raise ValueError(f"motors must be {self.n_links} flexdlcc.Motor (one per joint), got {motors!r}")
            limits = {"stall_torque": np.array([mt.K1 for mt in motors]), "speed_slope": np.array([mt.K2 for mt in motors])}
        ts, X, stats = _core.simulate(self._core, X0, t, tau, torque == "linear", mp, Ip, rtol, atol, S, **limits)
        tip, rigid = _core.tip_paths(self._core, X)
        return Simulation(ts, X, tip, rigid, stats)

    # ---- discrete maps (docs/method.md §2) ------------------------------------------------
    def discrete_map(self, X: Any, Ta: Any, Tb: Any = None, *, scheme: str = "rk4", n_sub: int = 1,
                     interval: float, payload_mass: float = 0.0, payload_inertia: float = 0.0,
                     jacobians: bool = True, torque: str | None = None):
        """One interval of the discrete map, X(j+1) = F_j(X(j), T, m_p, I_p).

        interval: Omega [s]; Ta = T(j) [N m]; Tb = T(j+1) (linear torque only); torque 'hold',
        'linear' or None (the scheme's own: linear for trapezoid). With jacobians, returns
        (X_next, Psi_x, Psi_p), Psi_p's columns being [T(j), (T(j+1),) m_p, I_p]."""
        scheme = _scheme(scheme)
        dmap = _map(scheme, n_sub, interval, torque)
        if not isinstance(jacobians, (bool, np.bool_)):
            raise ValueError(f"jacobians must be True or False, got {type(jacobians).__name__} {jacobians!r}")
        X = self._X(X)
        Ta = self._tau(Ta, "Ta")
        Tb = Ta if Tb is None else self._tau(Tb, "Tb")
        mp, Ip = self._payload(payload_mass, payload_inertia)
        return _core.interval_map(self._core, self._core.create_data(), dmap, X, Ta, Tb, mp, Ip, jacobians)

    def rollout(self, X1: Any, T: Any, *, scheme: str = "rk4", n_sub: int = 1, interval: float,
                payload_mass: float = 0.0, payload_inertia: float = 0.0, torque: str | None = None) -> np.ndarray:
        """Nonlinear discrete rollout from X1: T (m, n) [N m] held, or (m+1, n) node torques
        linear in between (torque 'linear', or scheme 'trapezoid') -> states (m+1, 2 n1)."""
        scheme = _scheme(scheme)
        dmap = _map(scheme, n_sub, interval, torque)
        X1 = self._X(X1, "X1")
        T = V.array(T, "T", (None, self.n_links))
        rows = 2 if dmap.linear_torque else 1
        if T.shape[0] < rows:
            raise ValueError(f"T must have at least {rows} row(s) for {'linear' if rows == 2 else 'held'} torque "
                             f"(m intervals: {'m + 1 node torques' if rows == 2 else 'm held torques'}), got {T.shape[0]}")
        mp, Ip = self._payload(payload_mass, payload_inertia)
        return _core.rollout(self._core, dmap, X1, T, mp, Ip)


#: The discrete maps (docs/method.md §2.1).
SCHEMES = ("euler", "trapezoid", "rk4", "gauss2", "radau3")
#: The torque between two nodes: held over the interval, or linear to the next node.
TORQUE_SHAPES = ("hold", "linear")


def _map(scheme: str, n_sub: Any, interval: Any, torque: Any) -> Any:
    if torque is not None and torque not in TORQUE_SHAPES:
        raise ValueError(f"torque must be 'hold', 'linear' or None, got {torque!r}")
    return _core.DiscreteMap(scheme, V.integer(n_sub, "n_sub", 1), V.positive(interval, "interval"), torque or "")


def _scheme(scheme: Any) -> str:
    if not isinstance(scheme, str) or scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {', '.join(repr(x) for x in SCHEMES)}, got {scheme!r}")
    return scheme
