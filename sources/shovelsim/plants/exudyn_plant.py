"""The Exudyn multibody shovel: the plant of the rigid model's interface, with an elastic rope.


Self-contained (numpy and exudyn only, parameters passed in) so that it can be packed into an FMU.

The links, in the machine frame (x forward, z up; the boom plane is the house's x-z plane), are an Exudyn
kinematic tree in minimal coordinates (theta1, -theta2, d3), Exudyn's recursive multibody dynamics:
- house and boom with the boom-point sheave: revolute about the vertical swing axis (its inertia about
  the axis includes the sheave and the swing motors reflected through their ratio);
- saddle: a small link, revolute about the house's y axis at the shipper shaft; handle and dipper:
  prismatic along the saddle's x (frame origin at the bail pin, x along the handle), with the payload a
  point mass at the payload's centre whose mass follows the input;
- hoist rope: ``ReevingSystemSprings`` from the drum over the sheave to the bail pin (axial stiffness
  EA, damping from a damping ratio), paid in by a winch coordinate with the hoist motors' and drum's
  inertia reflected (J k^2), driven by k T_h, with Coulomb and viscous friction and a brake that
  stops and then locks it (a coordinate constraint switched on);
- crowd: a coordinate carrying the crowd motor's reflected inertia (J_c k_c^2), driven by k_c T_c with
  friction, end stops and the dig resistance, tied to d3 by a stiff spring (the rack); the swing drive
  on theta1;
- the dig resistance, as in the rigid plant (one law, numerics.dig_speed in the machine file): against
  the crowd motion on the crowd coordinate and against the handle's rotation on theta2.

The sheaves of ``ReevingSystemSprings`` are torque free: the rope does not spin the sheave, so its
inertia about the axle plays no part. The sheave turns with the house; the load-pin force is what holds
it against its two rope legs and swings it (``_pin_force``).
"""

from __future__ import annotations

import math

import numpy as np

GRAVITY_DIRECTION = np.array([0.0, 0.0, -1.0])
HANDLE_EXTENSION, WINCH = 2, 3  # d3's and the winch's index among the system's coordinates (the tree's node first)
SADDLE_MASS = 200.0     # [kg] a light link carrying the prismatic joint (part of the house's mass budget)
SADDLE_INERTIA = 20.0   # [kg m^2]
RACK_STIFFNESS = 5.0e9  # [N/m] crowd rack and handle, axially: stiff against the rope, soft enough for 1 ms steps
ROPE_REGULARIZATION = 0.1  # [N] positive: the hoist rope cannot push (at most 0.1 N of compression, then slack)
# Internal steps one Newton matrix serves (modified Newton): built and factorized afresh every this many steps,
# and whenever the system changes discretely (payload, brake, step size). Building it is three quarters of a step
# with a fresh one; kept over 20 ms the Newton iterations stay at about two a step (docs/plant-exudyn.md).
NEWTON_MATRIX_STEPS = 20
# [N, the residual's unit] Newton converges at this residual whatever the relative reduction. Exudyn's default,
# 1e-10, lies below this system's rounding: the rack's stiffness times the rounding of d3 (5e9 N/m x 1e-15 m) leaves
# residuals of about 6e-6 that no iteration removes, so a step that starts quiet (initial residual below about
# 600, e.g. the brake slipping steadily) could never converge. 1e-4 N against forces of MN: nothing in the motion.
NEWTON_ABSOLUTE_TOLERANCE = 1e-4


def _parallel_axes(r) -> np.ndarray:
    """Skew(r)^T Skew(r) = |r|^2 I - r r^T [m^2]: a point mass's inertia per kg about a point r from it."""
    return r @ r * np.eye(3) - np.outer(r, r)


def _friction(speed, coulomb, viscous, smoothing, tanh=math.tanh):
    """Coulomb (smoothed over ``smoothing``) and viscous friction, the rigid plant's law; ``tanh`` lets the
    same law be recorded as an Exudyn symbolic expression."""
    return coulomb * tanh(speed / smoothing) + viscous * speed


def start_state(p: dict, model) -> dict:
    """The start's static rope tension and rope lengths, from the generated model (module `model`)."""
    q = (p["theta1_start"], p["theta2_start"], p["d3_start"])
    gravity = model.bias(p, q, (0.0, 0.0, 0.0), p.get("payload_start", 0.0))
    rope = model.rope(p, q, (0.0, 0.0, 0.0))
    return {"start_tension": -gravity[1] / rope[2],  # the handle rows: G = -Tp dl/dtheta2
            "rope_reference": model.rope(p, model.reference_configuration(p), (0.0, 0.0, 0.0))[0],
            "rope_variable_length_start": rope[0]}


def _contact_angle(c1, r1, c2, r2) -> float:
    """Where the rope leaves circle 1 (centre c1, radius r1, in the boom plane) for circle 2: the angle of the
    tangent point from c1. The rope wraps every circle the same way (over the sheave from the drum to the bail),
    so this is their outer common tangent, which touches both at this angle."""
    dx, dz = c2[0] - c1[0], c2[1] - c1[1]
    return math.atan2(dz, dx) + math.acos((r1 - r2) / math.hypot(dx, dz))


def rope_leg(c1, r1, c2, r2) -> tuple:
    """The free rope from circle 1 to circle 2 (boom plane, x and z): the angle of its tangent points from the
    circles' centres [rad], its length [m] and its unit vector."""
    angle = _contact_angle(c1, r1, c2, r2)
    n = (math.cos(angle), math.sin(angle))
    dx, dz = c2[0] + r2 * n[0] - c1[0] - r1 * n[0], c2[1] + r2 * n[1] - c1[1] - r1 * n[1]
    length = math.hypot(dx, dz)
    return angle, length, (dx / length, dz / length)


class ExudynShovel:
    """One Exudyn system advanced step by step with a persistent implicit solver."""

    INPUTS = ("swing_torque", "crowd_torque", "hoist_torque", "hoist_brake", "payload_mass", "dig_resistance")

    def __init__(self, p: dict, internal_step: float = 1e-3):
        import exudyn as exu

        self.exu, self.p, self.h = exu, dict(p), internal_step
        self.inputs = {"swing_torque": 0.0, "crowd_torque": 0.0, "hoist_torque": 0.0, "hoist_brake": True,
                       "payload_mass": 0.0, "dig_resistance": 0.0}
        self.SC = exu.SystemContainer()
        self.mbs = self.SC.AddSystem()
        self._add_links(p)
        mWinch, mFixed = self._add_hoist(p)
        self._add_drives(p, mWinch, mFixed)
        self._assemble_rope(p)
        self._init_solver(internal_step)

    @staticmethod
    def _utilities():
        import exudyn.utilities
        return exudyn.utilities

    # the links of the kinematic tree and its coordinates q = (theta1, -theta2, d3)
    HOUSE, SADDLE, HANDLE = 0, 1, 2

    def _add_links(self, p: dict) -> None:
        """House (with the boom and its sheave), saddle, and the handle with the dipper and the payload: a
        kinematic tree in the minimal coordinates (theta1, -theta2, d3), at the start configuration."""
        u, exu, mbs = self._utilities(), self.exu, self.mbs
        # house: revolute about z. The machine's house inertia includes the boom and its sheave (which turns with
        # the house: see _pin_force() for its share of the pin force); the saddle is a link of its own, so what
        # it adds is taken off.
        i_z = p["house_inertia"] + p["swing_inertia"] * p["swing_ratio"] ** 2 - SADDLE_MASS * p["saddle_x"] ** 2 - SADDLE_INERTIA
        m_h, m_d = p["handle_mass"], p["dipper_mass"]
        handle = (u.RigidBodyInertia(mass=m_h, inertiaTensor=np.diag([1e3, p["handle_inertia"], p["handle_inertia"]]))
                  .Translated([-p["handle_length"] / 2, 0.0, 0.0]))
        self._handle_and_dipper = handle + (u.RigidBodyInertia(mass=m_d, inertiaTensor=np.diag([p["dipper_inertia"]] * 3))
                                            .Translated([p["dipper_com_along"], 0.0, p["dipper_com_normal"]]))
        base = self._handle_and_dipper
        # about the bail pin the parts' inertias add; the payload's own inertia is the unit tensor (it keeps the
        # link regular), its centre r: I + M (|r|^2 I - r r^T)
        self._handle_base = (base.Mass(), base.Mass() * base.COM(), base.Inertia() + np.eye(3))
        self._payload_local = np.array([p["payload_com_along"], 0.0, p["payload_com_normal"]])
        self._payload_arm = _parallel_axes(self._payload_local)
        self.payload_set = max(1.0, p.get("payload_start", 0.0))
        self.inputs["payload_mass"] = self.payload_set
        start = [p["theta1_start"], -p["theta2_start"], p["d3_start"]]
        self.nTree = mbs.AddNode(u.NodeGenericODE2(referenceCoordinates=[0.0] * 3, initialCoordinates=start,
                                                   initialCoordinates_t=[0.0] * 3, numberOfODE2Coordinates=3))
        joints = [exu.JointType.RevoluteZ, exu.JointType.RevoluteY, exu.JointType.PrismaticX]
        offsets, turns = exu.Vector3DList(), exu.Matrix3DList()
        for offset in ([0.0, 0.0, 0.0], [p["saddle_x"], 0.0, p["saddle_z"]], [0.0, 0.0, 0.0]):
            offsets.Append(offset)
            turns.Append(np.eye(3))
        # (the house turns about z at the origin only, so of its inertia only i_z counts)
        self._fixed_links = [(link.Mass(), link.COM(), link.InertiaCOM()) for link in (
            u.RigidBodyInertia(mass=1.0e5, inertiaTensor=np.diag([i_z] * 3)),
            u.RigidBodyInertia(mass=SADDLE_MASS, inertiaTensor=np.diag([SADDLE_INERTIA] * 3)))]
        links = self._link_parameters(self.payload_set)
        self._link_lists = tuple(links.values())  # the handle's entries replaced at each payload change
        self.tree = mbs.AddObject(u.ObjectKinematicTree(
            nodeNumber=self.nTree, gravity=list(GRAVITY_DIRECTION * p["gravity"]), jointTypes=joints,
            linkParents=[-1, 0, 1], jointTransformations=turns, jointOffsets=offsets, **links))

    def _handle_link(self, payload_mass: float) -> tuple:
        """The handle link's mass [kg], centre of mass [m] and inertia about it [kg m^2]: the handle with the dipper
        and the payload of payload_mass [kg], a point mass at the payload's centre as rigidly fixed to the dipper as
        the dipper is to the handle. Its frame: origin at the bail pin, x along the handle. The inertia about the
        origin is affine in the payload's mass (``_handle_base``, ``_payload_arm``); about the centre c it is that
        less m (|c|^2 I - c c^T): Exudyn's RigidBodyInertia arithmetic without its checks, which cost 0.1 ms at
        each payload change (every 10 ms of digging)."""
        base_mass, base_moment, base_inertia = self._handle_base
        mass = base_mass + payload_mass
        com = (base_moment + payload_mass * self._payload_local) / mass
        inertia = base_inertia + payload_mass * self._payload_arm - mass * _parallel_axes(com)
        return mass, com, inertia

    def _link_parameters(self, payload_mass: float) -> dict:
        """The kinematic tree's link parameters with payload_mass [kg] in the dipper."""
        exu = self.exu
        inertias, centres, masses = exu.Matrix3DList(), exu.Vector3DList(), []
        for mass, com, inertia in self._fixed_links + [self._handle_link(payload_mass)]:
            inertias.Append(inertia)
            centres.Append(com)
            masses.append(mass)
        return {"linkInertiasCOM": inertias, "linkCOMs": centres, "linkMasses": masses}

    def _set_payload(self, payload_mass: float) -> None:
        """The handle link's parameters for payload_mass [kg] (Exudyn takes each parameter whole)."""
        inertias, centres, masses = self._link_lists
        masses[self.HANDLE], centres[self.HANDLE], inertias[self.HANDLE] = self._handle_link(payload_mass)
        for name, value in zip(("linkInertiasCOM", "linkCOMs", "linkMasses"), self._link_lists):  # as built
            self.mbs.SetObjectParameter(self.tree, name, value)
        self.payload_set = payload_mass
        self.matrix = None  # the mass matrix changed (kept, even 1 % off would cost more Newton iterations than it saves)

    def _link_marker(self, link: int, local=(0.0, 0.0, 0.0)):
        return self.mbs.AddMarker(self._utilities().MarkerKinematicTreeRigid(objectNumber=self.tree, linkNumber=link,
                                                                             localPosition=list(local)))

    def _coordinate_marker(self, node, coordinate: int = 0):
        return self.mbs.AddMarker(self._utilities().MarkerNodeCoordinate(nodeNumber=node, coordinate=coordinate))

    def _add_hoist(self, p: dict):
        """The winch coordinate (the drum's inertia), its brake and the elastic rope drum -> sheave -> bail pin;
        returns the winch's and the fixed coordinate's markers."""
        u = self._utilities()
        mbs, exu = self.mbs, self.exu
        # winch coordinate w: rope paid in [m]
        k = p["hoist_ratio"]
        self.nWinch = mbs.AddNode(u.NodeGenericODE2(referenceCoordinates=[0.0], initialCoordinates=[0.0],
                                                  initialCoordinates_t=[0.0], numberOfODE2Coordinates=1))
        mbs.AddObject(u.Mass1D(mass=p["hoist_inertia"] * k * k, nodeNumber=self.nWinch))
        mWinch = self._coordinate_marker(self.nWinch)
        mFixed = self._coordinate_marker(mbs.AddNode(u.NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0])))
        self.locked = bool(p.get("hoist_brake_start", True))
        self.brake = mbs.AddObject(u.CoordinateConstraint(markerNumbers=[mFixed, mWinch], offset=0.0,
                                                        activeConnector=self.locked))
        # the rope: drum -> sheave (both on the house) -> bail pin, shortened by the winch coordinate
        axes = exu.Vector3DList()
        for _ in range(3):
            axes.Append([0.0, 1.0, 0.0])
        points = [self._link_marker(self.HOUSE, [p["drum_x"], 0.0, p["drum_z"]]),
                  self._link_marker(self.HOUSE, [p["sheave_x"], 0.0, p["sheave_z"]]), self._link_marker(self.HANDLE)]
        self.rope = mbs.AddObject(u.ReevingSystemSprings(
            markerNumbers=points + [mWinch, mFixed], hasCoordinateMarkers=True, coordinateFactors=[-1.0, 0.0],
            stiffnessPerLength=p["rope_stiffness"], dampingPerLength=0.0, referenceLength=1.0, sheavesAxes=axes,
            sheavesRadii=[p["drum_radius"], p["sheave_radius"], 0.0], regularizationForce=ROPE_REGULARIZATION))
        return mWinch, mFixed

    def _add_drives(self, p: dict, mWinch, mFixed) -> None:
        """The drives, frictions, brake, end stops and dig resistance as coordinate connectors whose forces are
        symbolic user functions: expression trees Exudyn evaluates in C++, so no Python runs inside the solver's
        Newton iteration (a C host's thread need not hold the interpreter). The inputs are symbolic variables
        set between steps (``_symbols``)."""
        u = self._utilities()
        mbs, esym = self.mbs, self.exu.symbolic
        self._symbols = {name: esym.Real(name, 0.0) for name in
                         ("swing_torque", "crowd_torque", "hoist_torque", "dig_resistance", "braking", "d3")}
        self._symbol_values = dict.fromkeys(self._symbols, 0.0)  # what they hold (setting one is a binding call)
        self._symbolic_functions = []  # Exudyn keeps only a reference: the expression trees live here
        # crowd: a coordinate c carrying the crowd motor's reflected inertia, tied to the handle's d3 by the rack
        # (a stiff spring, d3 = d3_start + c where it is slack)
        self.nCrowd = mbs.AddNode(u.NodeGenericODE2(referenceCoordinates=[0.0], initialCoordinates=[0.0],
                                                  initialCoordinates_t=[0.0], numberOfODE2Coordinates=1))
        mbs.AddObject(u.Mass1D(mass=p["crowd_inertia"] * p["crowd_ratio"] ** 2, nodeNumber=self.nCrowd))
        mCrowd = self._coordinate_marker(self.nCrowd)
        swing_angle, handle_angle, extension = (self._coordinate_marker(self.nTree, i) for i in range(3))
        link_mass = p["crowd_inertia"] * p["crowd_ratio"] ** 2 + p["handle_mass"] + p["dipper_mass"]
        mbs.AddObject(u.CoordinateSpringDamper(markerNumbers=[mCrowd, extension], stiffness=RACK_STIFFNESS, offset=p["d3_start"],
                                               damping=2.0 * 0.3 * math.sqrt(RACK_STIFFNESS * link_mass)))
        for marker, law in ((swing_angle, self._swing_torque), (mCrowd, self._crowd_force), (mWinch, self._hoist_force),
                            (handle_angle, self._handle_dig_torque)):
            drive = mbs.AddObject(u.CoordinateSpringDamper(markerNumbers=[mFixed, marker]))
            self._symbolic(drive, "springForceUserFunction", law, u)

    def _symbolic(self, item, name, law, u) -> None:
        """Record law(coordinate, rate) as the connector's symbolic user function."""
        def function(mbs, t, item_number, coordinate, rate, stiffness, damping, offset):
            return law(coordinate, rate)
        made = u.CreateSymbolicUserFunction(self.mbs, function, name, item)
        self._symbolic_functions.append(made)
        self.mbs.SetObjectParameter(item, name, made)

    def _assemble_rope(self, p: dict) -> None:
        """Assemble; the rope's unstretched length from the start tension and its damping from a damping ratio."""
        mbs, exu = self.mbs, self.exu
        m_h, m_d = p["handle_mass"], p["dipper_mass"]
        mbs.Assemble()
        # the rope's unstretched length: the rigid model's static tension at the start configuration
        length = mbs.GetObjectOutput(self.rope, exu.OutputVariableType.Distance)
        self.rope_length_start = length
        mbs.SetObjectParameter(self.rope, "referenceLength", length / (1.0 + p["start_tension"] / p["rope_stiffness"]))
        # damping from a damping ratio of the bounce mode (suspended mass on the rope spring)
        stiffness = p["rope_stiffness"] / length
        suspended = m_h + m_d + max(p.get("payload_start", 0.0), 0.0)
        damping = 2.0 * p["rope_damping_ratio"] * math.sqrt(stiffness * suspended) * length
        mbs.SetObjectParameter(self.rope, "dampingPerLength", damping)
        # the rope's law and its fixed leg, drum -> sheave (both in the house), for the tension's output (_rope)
        self._rope_law = (mbs.GetObjectParameter(self.rope, "referenceLength"), p["rope_stiffness"], damping)
        sheave = (p["sheave_x"], p["sheave_z"])
        self._drum_contact, self._drum_leg_length, drum_leg = rope_leg((p["drum_x"], p["drum_z"]), p["drum_radius"],
                                                                       sheave, p["sheave_radius"])
        self._to_drum = (-drum_leg[0], -drum_leg[1])  # from the sheave along the rope to the drum

    def _init_solver(self, internal_step: float) -> None:
        exu, p = self.exu, self.p
        k = p["hoist_ratio"]
        self.settings = exu.SimulationSettings()
        ti = self.settings.timeIntegration
        ti.numberOfSteps = 1
        ti.endTime = internal_step
        ti.newton.useModifiedNewton = True
        ti.newton.absoluteTolerance = NEWTON_ABSOLUTE_TOLERANCE
        # The trapezoidal rule (Newmark, beta 1/4, gamma 1/2) with index-2 constraints, not the generalized-alpha
        # method: it has no algorithmic accelerations beside the system's, so the system state (coordinates,
        # rates, accelerations) is all there is to save and restore (get_state); second order as well, and the
        # rope's own damping is physical. Its motion agrees with generalized-alpha (spectral radius 0.8) to
        # 1e-8 rad over a second of swinging (docs/plant-exudyn.md).
        alpha = ti.generalizedAlpha
        alpha.useNewmark, alpha.newmarkBeta, alpha.newmarkGamma = True, 0.25, 0.5
        alpha.useIndex2Constraints = True
        # Eigen's dense LU for the Newton matrix (6 x 6: five coordinates and the brake's constraint): a doStep of one
        # internal step, which factorizes it once, costs about half what it does with Exudyn's default dense solver
        # (docs/plant-exudyn.md)
        self.settings.linearSolver.solverType = exu.LinearSolverType.EigenDense
        ti.verboseMode = 0
        self.settings.solution.file.write = False
        self.settings.solution.sensors.writePeriod = 1e9
        self.solver = exu.MainSolverImplicitSecondOrder()
        self.solver.InitializeSolver(self.mbs, self.settings)
        self._it, self._conv = self.solver.it, self.solver.conv  # kept: each attribute access costs a binding call
        self._configuration = (exu.ConfigurationType.Current, exu.ConfigurationType.StartOfStep)
        self._system_data = self.mbs.systemData
        self._jacobians = self._it.newtonJacobiCount
        self._step_size_set = None  # the step size last given to the solver
        self.matrix = None  # where the Newton matrix in use was built (_advance); None: build one at the next step
        self._state = None  # the system state and accelerations now (read once after a step), None: read them
        self.time = 0.0
        self.last_drum_speed = 0.0
        self.hoist_offset = k * (p["rope_reference"] - p["rope_variable_length_start"])

    # -- state: everything the next step depends on --------------------------------------------------------
    _OWN_STATE = ("time", "last_drum_speed", "locked", "payload_set")

    def _configurations(self):
        current, start_of_step = self._configuration
        return {"current": current, "start_of_step": start_of_step}

    def get_state(self) -> dict:
        """The plant's state as plain numbers and lists (JSON keeps them exactly): Exudyn's system state
        (coordinates, rates, algebraic and data coordinates) and accelerations in the current and start-of-step
        configurations, the solver's time and step count, the brake's lock, the payload's mass, the inputs, the
        plant's own bookkeeping, and where the Newton matrix in use was built (the start of an earlier step)."""
        data, it = self.mbs.systemData, self._it
        system = {name: {"state": [np.asarray(x, dtype=float).tolist() for x in data.GetSystemState(configuration=c)],
                         "accelerations": np.asarray(data.GetODE2Coordinates_tt(configuration=c), dtype=float).tolist()}
                  for name, c in self._configurations().items()}
        matrix = None
        if self.matrix is not None:
            matrix = dict(self.matrix, state=[np.asarray(x, dtype=float).tolist() for x in self.matrix["state"]],
                          accelerations=np.asarray(self.matrix["accelerations"], dtype=float).tolist())
        return {"system": system, "solver": [it.currentTime, it.startTime, it.currentStepIndex],
                "brake": [float(self.mbs.GetObjectParameter(self.brake, "offset")),
                          bool(self.mbs.GetObjectParameter(self.brake, "activeConnector"))],
                "inputs": dict(self.inputs), "own": {k: getattr(self, k) for k in self._OWN_STATE},
                "newton_matrix": matrix}

    def set_state(self, state: dict) -> None:
        """Restore a get_state() of this plant (the same parameters): the next steps repeat the saved run's. The
        Newton matrix cannot be saved; it is rebuilt where it was, by repeating the step that built it."""
        offset, locked = state["brake"]
        self.mbs.SetObjectParameter(self.brake, "offset", offset)
        self.mbs.SetObjectParameter(self.brake, "activeConnector", locked)
        self.inputs.update(state["inputs"])
        for key, value in state["own"].items():
            setattr(self, key, value)
        self._set_payload(self.payload_set)
        matrix = state.get("newton_matrix")
        if matrix is not None:  # the brake and the payload are as they were then: a change builds a new matrix
            self._set_configuration(matrix["state"], matrix["accelerations"], matrix["time"], start_of_step=True)
            for name, value in matrix["symbols"].items():
                self._set_symbol(name, value)
            if not self._newton(matrix["dt"], fresh=True)[0]:
                raise RuntimeError("the saved state's Newton matrix could not be rebuilt")
        data, it = self.mbs.systemData, self._it
        for name, c in self._configurations().items():
            saved = state["system"][name]
            data.SetSystemState([np.array(x, dtype=float) for x in saved["state"]], configuration=c)
            data.SetODE2Coordinates_tt(np.array(saved["accelerations"], dtype=float), configuration=c)
        it.currentTime, it.startTime, it.currentStepIndex = state["solver"]
        self.matrix = matrix
        self._state = None

    # -- connector laws, recorded once as symbolic expressions (a connector's force opposes its coordinate) --
    def _swing_torque(self, rotation, angular_velocity):
        """The swing drive on the house: ratio (T_swing - friction(ratio w)); w the house's rate."""
        p, esym = self.p, self.exu.symbolic
        ratio = p["swing_ratio"]
        friction = _friction(ratio * angular_velocity, p["swing_coulomb"], p["swing_viscous"], p["friction_speed"],
                             esym.tanh)
        return -ratio * (self._symbols["swing_torque"] - friction)

    def _crowd_force(self, c, c_dot):
        """On the crowd coordinate c (d3 = d3_start + c): the crowd drive with its friction, the dig resistance
        against the crowd motion and the end stops."""
        p, esym, symbols = self.p, self.exu.symbolic, self._symbols
        d3, d3_dot = p["d3_start"] + c, c_dot
        ratio = p["crowd_ratio"]
        force = ratio * (symbols["crowd_torque"] - _friction(ratio * d3_dot, p["crowd_coulomb"], p["crowd_viscous"],
                                                             p["friction_speed"], esym.tanh))
        force = force - symbols["dig_resistance"] * esym.tanh(d3_dot / p["dig_speed"])
        force = force + esym.IfThenElse(d3 < p["crowd_min"], p["stop_stiffness"] * (p["crowd_min"] - d3)
                                        - p["stop_damping"] * esym.min(d3_dot, 0.0), esym.Real(0.0))
        force = force - esym.IfThenElse(d3 > p["crowd_max"], p["stop_stiffness"] * (d3 - p["crowd_max"])
                                        + p["stop_damping"] * esym.max(d3_dot, 0.0), esym.Real(0.0))
        return -force  # along d3 and c

    def _hoist_force(self, w, w_dot):
        """On the winch coordinate w (rope paid in): k (T_hoist - friction(k w') - braking T_brake tanh(k w' / v)),
        ``braking`` 1 while the brake slips (set, not yet locked)."""
        p, esym, symbols = self.p, self.exu.symbolic, self._symbols
        k = p["hoist_ratio"]
        speed = k * w_dot
        torque = symbols["hoist_torque"] - _friction(speed, p["hoist_coulomb"], p["hoist_viscous"], p["friction_speed"],
                                                    esym.tanh)
        torque = torque - symbols["braking"] * p["brake_torque"] * esym.tanh(speed / p["friction_speed"])
        return -k * torque

    def _handle_dig_torque(self, minus_theta2, minus_theta2_dot):
        """The dig resistance at the bail pin against the handle's rotation, the rigid plant's law: the
        generalized force -dig d3 tanh(d3 theta2' / dig_speed) on theta2, here on the tree's coordinate -theta2
        (d3 as at the step's start: it moves less than a millimetre in a step)."""
        symbols = self._symbols
        d3 = symbols["d3"]
        return symbols["dig_resistance"] * d3 * self.exu.symbolic.tanh(d3 * minus_theta2_dot / self.p["dig_speed"])

    def _current_state(self):
        """Exudyn's system state now (coordinates, rates, ODE1, algebraic and data coordinates) and the
        accelerations, read once after a step: the outputs, the next step's start and the inputs use them."""
        if self._state is None:
            # (positional arguments: a keyword costs pybind11 half a microsecond a call, a fifth of the call)
            data, current = self._system_data, self._configuration[0]
            self._state = (data.GetSystemState(current), data.GetODE2Coordinates_tt(current))
        return self._state

    def _coordinates(self):
        """The system's coordinates and their rates: the tree's (theta1, -theta2, d3) first, then the winch's."""
        state = self._current_state()[0]
        return state[0], state[1]

    # -- stepping ---------------------------------------------------------------------------------------
    def set_inputs(self, **values):
        for key, value in values.items():
            if key not in self.inputs:
                raise KeyError(key)
            self.inputs[key] = bool(value) if key == "hoist_brake" else (float(value) if math.isfinite(value) else 0.0)

    def _set_symbol(self, name: str, value: float) -> None:
        if self._symbol_values.get(name) != value:
            self._symbols[name].SetValue(value)
            self._symbol_values[name] = value

    def step(self, h: float) -> None:
        """Advance by h [s] in internal steps: the inputs, the payload and the brake are set between steps
        (the lock is decided after each step while the brake slips)."""
        n = max(1, int(math.ceil(h / self.h - 1e-9)))
        dt = h / n
        mbs = self.mbs
        mass = max(1.0, self.inputs["payload_mass"])
        if abs(mass - self.payload_set) > 1e-9:
            self._set_payload(mass)
        if not self.inputs["hoist_brake"]:
            self.last_drum_speed = 0.0
            if self.locked:
                mbs.SetObjectParameter(self.brake, "activeConnector", False)
                self.locked = False
                self.matrix = None
        for name in ("swing_torque", "crowd_torque", "hoist_torque", "dig_resistance"):
            self._set_symbol(name, self.inputs[name])
        # d3 as at the step's start: it moves a few mm in a step, < 0.1 % of the dig torque
        self._set_symbol("d3", float(self._coordinates()[0][HANDLE_EXTENSION]))
        for _ in range(n):
            slipping = self.inputs["hoist_brake"] and not self.locked
            self._set_symbol("braking", 1.0 if slipping else 0.0)
            self._advance(dt)
            if slipping:
                self._lock_when_stopped()

    def _set_configuration(self, state, accelerations, time: float, start_of_step: bool = False) -> None:
        """The current configuration (and the start of step's as well) and the solver's time: a step's start, to
        repeat it."""
        data = self.mbs.systemData
        for configuration in self._configuration[:2 if start_of_step else 1]:
            data.SetSystemState([np.array(x, dtype=float) for x in state], configuration=configuration)
            data.SetODE2Coordinates_tt(np.array(accelerations, dtype=float), configuration=configuration)
        self._it.currentTime = time
        self._state = None

    def _newton(self, dt: float, fresh: bool):
        """One internal step's Newton iteration from the current configuration, as Exudyn's ``SolveSteps`` does it
        (its loop body, less the output), with the Newton matrix kept from the step before unless fresh. Returns
        whether it converged and how many matrices it built."""
        it = self._it
        if self._step_size_set != dt:
            it.currentStepSize = self._step_size_set = dt
            it.endTime = math.inf  # the solver's end time would shorten the last step: the plant's steps end
        self.solver.InitializeStep(self.mbs, self.settings)  # the time to time + dt
        if fresh:
            self._conv.jacobianUpdateRequested = True
        converged = self.solver.DiscontinuousIteration(self.mbs, self.settings)
        count = it.newtonJacobiCount
        built, self._jacobians = count - self._jacobians, count
        return converged, built

    def _advance(self, dt: float) -> None:
        """One internal step of dt [s]. The Newton matrix (modified Newton) is kept from step to step: built
        afresh every NEWTON_MATRIX_STEPS steps, after a discrete change (self.matrix None) and when the step
        size changes. ``self.matrix`` records the start of the step that built the matrix in use (state, time,
        step size, inputs), so that a restored state rebuilds the same one (set_state). A step in which Exudyn
        built one itself (slow convergence: it may restart from the start-of-step configuration, which is set
        only then) is repeated with a fresh one; one that does not converge then is Exudyn's ``SolveSteps``
        (with its step-size reduction)."""
        state, accelerations = self._current_state()
        self._state = None  # the step moves it
        matrix = self.matrix
        fresh = matrix is None or matrix["dt"] != dt or matrix["age"] >= NEWTON_MATRIX_STEPS
        converged, built = self._newton(dt, fresh)
        if not converged or built > (1 if fresh else 0):
            self._set_configuration(state, accelerations, self.time, start_of_step=True)
            fresh = True
            converged, built = self._newton(dt, fresh)
            if not converged:
                self._set_configuration(state, accelerations, self.time, start_of_step=True)
                self._solve_steps(1, dt)
                self.matrix = None
                return
        if built > 1:
            self.matrix = None
        elif fresh:
            self.matrix = {"state": state, "accelerations": accelerations, "time": self.time, "dt": dt,
                           "symbols": dict(self._symbol_values), "age": 1}
        else:
            matrix["age"] += 1
        self.time += dt

    def _solve_steps(self, steps: int, dt: float) -> None:
        """Exudyn's SolveSteps over steps of dt from self.time (a new Newton matrix, step-size reduction)."""
        ti = self.settings.timeIntegration
        ti.numberOfSteps = steps
        ti.endTime = self._it.endTime = self.time + steps * dt
        self._it.currentStepSize = dt
        self._step_size_set = None  # SolveSteps sets its own
        self._state = None
        if not self.solver.SolveSteps(self.mbs, self.settings):
            raise RuntimeError(f"Exudyn did not converge at t = {self.time:.6g} s")
        self._jacobians = self._it.newtonJacobiCount
        self.time += steps * dt

    def _lock_when_stopped(self) -> None:
        """The brake locks the drum once it has stopped: its speed is small or has just changed sign."""
        q, q_dot = self._coordinates()
        w, w_dot = float(q[WINCH]), float(q_dot[WINCH])
        speed = self.p["hoist_ratio"] * w_dot
        stopped = abs(speed) < self.p["brake_lock_speed"] or speed * self.last_drum_speed < 0.0
        self.last_drum_speed = speed
        if stopped:
            self.mbs.SetObjectParameter(self.brake, "offset", w)
            self.mbs.SetObjectParameter(self.brake, "activeConnector", True)
            self.locked = True
            self.matrix = None

    def outputs(self) -> dict:
        """The plant's outputs; positions in the boom plane (the house's x-z plane)."""
        p = self.p
        q, q_dot = (x.tolist() for x in self._coordinates())
        (theta1, minus_theta2, d3), (theta1_dot, minus_theta2_dot, d3_dot) = q[:3], q_dot[:3]
        w, w_dot = q[WINCH], q_dot[WINCH]
        theta2, theta2_dot = -minus_theta2, -minus_theta2_dot
        along, normal = (math.cos(theta2), math.sin(theta2)), (-math.sin(theta2), math.cos(theta2))
        bail = (p["saddle_x"] + d3 * along[0], p["saddle_z"] + d3 * along[1])
        bail_rate = (d3_dot * along[0] + d3 * theta2_dot * normal[0], d3_dot * along[1] + d3 * theta2_dot * normal[1])
        tension, leave, to_bail = self._rope(bail, bail_rate, w, w_dot)
        pin_x, pin_y = self._pin_force(tension, to_bail, theta1_dot)
        k = p["hoist_ratio"]
        return {
            "swing_motor_angle": p["swing_ratio"] * theta1, "crowd_motor_angle": p["crowd_ratio"] * d3,
            "hoist_motor_angle": k * w + self.hoist_offset,
            "swing_motor_speed": p["swing_ratio"] * theta1_dot, "crowd_motor_speed": p["crowd_ratio"] * d3_dot,
            "hoist_motor_speed": k * w_dot,
            "theta1": theta1, "theta2": theta2, "d3": d3,
            "theta1_dot": theta1_dot, "theta2_dot": theta2_dot, "d3_dot": d3_dot,
            "dipper_x": bail[0] + p["dipper_com_along"] * along[0] + p["dipper_com_normal"] * normal[0],
            "dipper_z": bail[1] + p["dipper_com_along"] * along[1] + p["dipper_com_normal"] * normal[1],
            # the included angle at the sheave: from the leg to the bail pin, psi1 from the drum's leg
            "rope_tension": tension, "rope_angle": leave + math.pi / 2 - p["psi1"],
            "pin_force_x": pin_x, "pin_force_y": pin_y,
            "payload_true": max(0.0, self.inputs["payload_mass"]), "brake_holding": self.locked,
            "rope_slack": tension <= 0.0,
        }

    def _rope(self, bail, bail_rate, w: float, w_dot: float) -> tuple:
        """The rope's tension [N], where it leaves the sheave for the bail pin (the tangent point's angle from the
        sheave's centre [rad]) and that leg's unit vector, for the bail pin at ``bail`` [m] moving at ``bail_rate``
        [m/s] (boom plane) and the winch at w [m], w_dot [m/s].

        Exudyn's law of the ReevingSystemSprings, written out: its own output of it recomputes the kinematic tree
        for each of the rope's three markers, 7 of the outputs' 10 us; a test holds the two within 1e-9 (1e-11).
        The rope's length L is the drum's leg, the wrap on the sheave and the leg to the bail pin; its rate L' the
        bail pin's along that leg (the house's turning moves the three points alike, and the wrap's change cancels
        the tangent point's, as Exudyn takes it); with Lr = L0 - w paid in, F = ((L - Lr) EA + (L' - Lr') DA) / Lr,
        a compression regularised to f tanh(F / f) (f = ROPE_REGULARIZATION)."""
        p = self.p
        leave, leg, to_bail = rope_leg((p["sheave_x"], p["sheave_z"]), p["sheave_radius"], bail, 0.0)
        wrap = (self._drum_contact - leave) % (2.0 * math.pi)
        length = self._drum_leg_length + p["sheave_radius"] * wrap + leg
        rate = to_bail[0] * bail_rate[0] + to_bail[1] * bail_rate[1]
        reference, stiffness, damping = self._rope_law
        force = ((length - (reference - w)) * stiffness + (rate + w_dot) * damping) / (reference - w)
        if force < 0.0:
            force = ROPE_REGULARIZATION * math.tanh(force / ROPE_REGULARIZATION)
        return force, leave, to_bail

    def _pin_force(self, tension: float, to_bail, swing_rate: float):
        """The load-pin force in the boom-plane frame (x towards the cabin, y down), the sheave's static weight
        tared out: what holds the sheave against the pull of its two rope legs (to_bail: the leg to the bail pin's
        unit vector) and moves it with the house.
        The sheave turns with the house about the swing axis (its spin about the axle is torque free), so of its
        inertia only the centripetal force m w^2 r lies in the boom plane (the tangential one is across it)."""
        p = self.p
        pull_x = tension * (self._to_drum[0] + to_bail[0])  # the ropes' pull on the sheave (house x, z)
        pull_z = tension * (self._to_drum[1] + to_bail[1])
        centripetal = p["sheave_mass"] * swing_rate ** 2 * p["sheave_x"]
        return -pull_x - centripetal, -pull_z
