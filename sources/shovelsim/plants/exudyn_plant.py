"""The Exudyn multibody shovel: the plant of the rigid model's interface, with an elastic rope.


Self-contained (numpy and exudyn only, parameters passed in) so that it can be packed into an FMU.

Bodies, in the machine frame (x forward, z up; the boom plane is the house's x-z plane):
- house and boom: one body on a revolute joint about the vertical swing axis (its inertia about the
  axis includes the swing motors reflected through their ratio);
- boom-point sheave: a body on a revolute joint on the house (the report's mass and inertia); its
  joint reaction is the load-pin force (the sheave's static weight tared out, its inertia kept);
- saddle: a small body on a revolute joint on the house; handle and dipper: one body on a prismatic
  joint in the saddle (frame origin at the bail pin, x along the handle); payload: a point mass fixed
  to the handle whose mass follows the input;
- hoist rope: ``ReevingSystemSprings`` from the drum over the sheave to the bail pin (axial stiffness
  EA, damping from a damping ratio), paid in by a winch coordinate with the hoist motors' and drum's
  inertia reflected (J k^2), driven by k T_h, with Coulomb and viscous friction and a brake that
  stops and then locks it (a coordinate constraint switched on);
- crowd: a coordinate carrying the crowd motor's reflected inertia (J_c k_c^2), driven by k_c T_c with
  friction, end stops and the dig resistance, tied to the saddle-to-bail-pin distance by a stiff
  two-point link (the rack); swing torque on the house;
- the dig resistance, as in the rigid plant (one law, numerics.dig_speed in the machine file): against
  the crowd motion on the crowd coordinate and against the handle's rotation as a torque on the handle.

The sheaves of ``ReevingSystemSprings`` are torque free: the rope does not spin the sheave, so its
inertia about the axle plays no part (its mass does, in the pin force under swing).
"""

from __future__ import annotations

import math

import numpy as np

GRAVITY_DIRECTION = np.array([0.0, 0.0, -1.0])
SADDLE_MASS = 200.0     # [kg] a light body carrying the prismatic joint (part of the house's mass budget)
SADDLE_INERTIA = 20.0   # [kg m^2]
REGULARIZATION = -1.0  # negative: the rack link also carries compression (a rope would go slack)
ROPE_REGULARIZATION = 0.1  # [N] positive: the hoist rope cannot push (at most 0.1 N of compression, then slack)
RACK_STIFFNESS = 5.0e9  # [N/m] crowd rack and handle, axially: stiff against the rope, soft enough for 1 ms steps


def _rot_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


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


def rope_angle(p: dict, bail_xz) -> float:
    """Included rope angle alpha at the sheave for a bail pin at (x, z) in the boom plane."""
    dx, dz = bail_xz[0] - p["sheave_x"], bail_xz[1] - p["sheave_z"]
    tangent = math.atan2(dz, dx) + math.acos(p["sheave_radius"] / math.hypot(dx, dz))
    return tangent + math.pi / 2 - p["psi1"]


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
        self._gravity = list(GRAVITY_DIRECTION * p["gravity"])
        self._R1 = _rot_z(p["theta1_start"])
        self._ground = self.mbs.AddObject(self._utilities().ObjectGround())
        self._add_links(p)
        mWinch, mFixed = self._add_hoist(p)
        self._add_drives(p, mWinch, mFixed)
        self._assemble_rope(p)
        self._init_solver(internal_step)

    @staticmethod
    def _utilities():
        import exudyn.utilities
        return exudyn.utilities

    def _world(self, x, z):
        """A point of the boom plane at the start, in the world frame."""
        return list(self._R1 @ np.array([x, 0.0, z]))

    def _body(self, mass, inertia, position, rotation, com=(0.0, 0.0, 0.0), gravity=True):
        u = self._utilities()
        inertia = u.RigidBodyInertia(mass=mass, inertiaTensor=np.diag(inertia), com=list(com)) if np.ndim(inertia) == 1 else inertia
        made = self.mbs.CreateRigidBody(inertia=inertia, nodeType=self.exu.NodeType.RotationEulerParameters,
                                        referencePosition=list(position), referenceRotationMatrix=rotation,
                                        gravity=self._gravity if gravity else [0, 0, 0], returnDict=True)
        return made["nodeNumber"], made["bodyNumber"]

    def _marker(self, b, local=(0.0, 0.0, 0.0)):
        return self.mbs.AddMarker(self._utilities().MarkerBodyRigid(bodyNumber=b, localPosition=list(local)))

    def _add_links(self, p: dict) -> None:
        """House, sheave, saddle, handle with the dipper, and the payload, at the start configuration."""
        u = self._utilities()
        GenericJoint, RigidBodyInertia = u.GenericJoint, u.RigidBodyInertia
        mbs, body, marker, world, R1, ground = self.mbs, self._body, self._marker, self._world, self._R1, self._ground
        theta2, d3 = p["theta2_start"], p["d3_start"]
        # house: revolute about z at the origin. The machine's house inertia includes the boom and its
        # sheave; the sheave and the saddle are separate bodies here, so what they add is taken off.
        i_z = (p["house_inertia"] + p["swing_inertia"] * p["swing_ratio"] ** 2
               - p["sheave_mass"] * p["sheave_x"] ** 2 - p["sheave_inertia_radial"]
               - SADDLE_MASS * p["saddle_x"] ** 2 - SADDLE_INERTIA)
        self.nHouse, self.bHouse = body(1.0e5, [i_z, i_z, i_z], [0, 0, 0], R1, gravity=False)
        mbs.AddObject(GenericJoint(markerNumbers=[marker(ground), marker(self.bHouse)], constrainedAxes=[1, 1, 1, 1, 1, 0]))
        # sheave: revolute about the house's y axis
        sheave_local = [p["sheave_x"], 0.0, p["sheave_z"]]
        self.nSheave, self.bSheave = body(p["sheave_mass"], [p["sheave_inertia_radial"], p["sheave_inertia"],
                                                             p["sheave_inertia_radial"]], world(*sheave_local[::2]), R1)
        self.jSheave = mbs.AddObject(GenericJoint(markerNumbers=[marker(self.bHouse, sheave_local), marker(self.bSheave)],
                                                  constrainedAxes=[1, 1, 1, 1, 0, 1]))
        # saddle and handle
        saddle_local = [p["saddle_x"], 0.0, p["saddle_z"]]
        R2 = R1 @ _rot_y(-theta2)
        self.nSaddle, self.bSaddle = body(SADDLE_MASS, [SADDLE_INERTIA] * 3, world(*saddle_local[::2]), R2)
        mbs.AddObject(GenericJoint(markerNumbers=[marker(self.bHouse, saddle_local), marker(self.bSaddle)],
                                   constrainedAxes=[1, 1, 1, 1, 0, 1]))
        m_h, m_d = p["handle_mass"], p["dipper_mass"]
        c_h = np.array([-p["handle_length"] / 2, 0.0, 0.0])
        c_d = np.array([p["dipper_com_along"], 0.0, p["dipper_com_normal"]])
        handle = (RigidBodyInertia(mass=m_h, inertiaTensor=np.diag([1e3, p["handle_inertia"], p["handle_inertia"]]))
                  .Translated(list(c_h)))
        handle = handle + (RigidBodyInertia(mass=m_d, inertiaTensor=np.diag([p["dipper_inertia"]] * 3)).Translated(list(c_d)))
        e = np.array([math.cos(theta2), 0.0, math.sin(theta2)])
        bail = np.array(saddle_local) + d3 * e
        self.nHandle, self.bHandle = body(0, handle, R1 @ bail, R2)
        mbs.AddObject(GenericJoint(markerNumbers=[marker(self.bSaddle), marker(self.bHandle, [-d3, 0, 0])],
                                   constrainedAxes=[0, 1, 1, 1, 1, 1]))
        # payload: a point mass on the handle
        payload_local = [p["payload_com_along"], 0.0, p["payload_com_normal"]]
        self.payload_set = max(1.0, p.get("payload_start", 0.0))
        self.inputs["payload_mass"] = self.payload_set
        self.nPayload, self.bPayload = body(self.payload_set, [1.0, 1.0, 1.0],
                                            R1 @ (bail + _rot_y(-theta2) @ np.array(payload_local)), R2)
        mbs.AddObject(GenericJoint(markerNumbers=[marker(self.bHandle, payload_local), marker(self.bPayload)],
                                   constrainedAxes=[1, 1, 1, 1, 1, 1]))

    def _add_hoist(self, p: dict):
        """The winch coordinate (the drum's inertia), its brake and the elastic rope drum -> sheave -> bail pin;
        returns the winch's and the fixed coordinate's markers."""
        u = self._utilities()
        mbs, marker, exu = self.mbs, self._marker, self.exu
        # winch coordinate w: rope paid in [m]
        k = p["hoist_ratio"]
        self.nWinch = mbs.AddNode(u.NodeGenericODE2(referenceCoordinates=[0.0], initialCoordinates=[0.0],
                                                  initialCoordinates_t=[0.0], numberOfODE2Coordinates=1))
        mbs.AddObject(u.Mass1D(mass=p["hoist_inertia"] * k * k, nodeNumber=self.nWinch))
        mWinch = mbs.AddMarker(u.MarkerNodeCoordinate(nodeNumber=self.nWinch, coordinate=0))
        nFixed = mbs.AddNode(u.NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
        mFixed = mbs.AddMarker(u.MarkerNodeCoordinate(nodeNumber=nFixed, coordinate=0))
        self.locked = bool(p.get("hoist_brake_start", True))
        self.brake = mbs.AddObject(u.CoordinateConstraint(markerNumbers=[mFixed, mWinch], offset=0.0,
                                                        activeConnector=self.locked))
        # the rope: drum -> sheave -> bail pin, shortened by the winch coordinate
        axes = exu.Vector3DList()
        for _ in range(3):
            axes.Append([0.0, 1.0, 0.0])
        drum_local = [p["drum_x"], 0.0, p["drum_z"]]
        self.rope = mbs.AddObject(u.ReevingSystemSprings(
            markerNumbers=[marker(self.bHouse, drum_local), marker(self.bSheave), marker(self.bHandle), mWinch, mFixed],
            hasCoordinateMarkers=True, coordinateFactors=[-1.0, 0.0], stiffnessPerLength=p["rope_stiffness"],
            dampingPerLength=0.0, referenceLength=1.0, sheavesAxes=axes,
            sheavesRadii=[p["drum_radius"], p["sheave_radius"], 0.0], regularizationForce=ROPE_REGULARIZATION))
        return mWinch, mFixed

    def _add_drives(self, p: dict, mWinch, mFixed) -> None:
        """The drives, frictions, brake, end stops and dig resistance as Exudyn connectors whose forces are
        symbolic user functions: expression trees Exudyn evaluates in C++, so no Python runs inside
        ``SolveSteps`` (a C host's thread need not hold the interpreter). The inputs are symbolic variables
        set between steps (``_symbols``)."""
        u = self._utilities()
        mbs, marker, exu = self.mbs, self._marker, self.exu
        esym = exu.symbolic
        d3, m_h, m_d = p["d3_start"], p["handle_mass"], p["dipper_mass"]
        self._symbols = {name: esym.Real(name, 0.0) for name in
                         ("swing_torque", "crowd_torque", "hoist_torque", "dig_resistance", "braking", "d3")}
        self._symbolic_functions = []  # Exudyn keeps only a reference: the expression trees live here
        # crowd: a coordinate c carrying the crowd motor's reflected inertia, tied to the saddle-to-bail-pin
        # distance by a stiff two-point link (the rack) so that d3 = d3_start - c
        self.nCrowd = mbs.AddNode(u.NodeGenericODE2(referenceCoordinates=[0.0], initialCoordinates=[0.0],
                                                  initialCoordinates_t=[0.0], numberOfODE2Coordinates=1))
        mbs.AddObject(u.Mass1D(mass=p["crowd_inertia"] * p["crowd_ratio"] ** 2, nodeNumber=self.nCrowd))
        mCrowd = mbs.AddMarker(u.MarkerNodeCoordinate(nodeNumber=self.nCrowd, coordinate=0))
        no_sheaves = exu.Vector3DList()
        no_sheaves.Append([0.0, 1.0, 0.0])
        no_sheaves.Append([0.0, 1.0, 0.0])
        link_mass = p["crowd_inertia"] * p["crowd_ratio"] ** 2 + m_h + m_d
        self.crowd_link = mbs.AddObject(u.ReevingSystemSprings(
            markerNumbers=[marker(self.bSaddle), marker(self.bHandle), mCrowd, mFixed], hasCoordinateMarkers=True,
            coordinateFactors=[-1.0, 0.0], stiffnessPerLength=RACK_STIFFNESS * d3,
            dampingPerLength=2.0 * 0.3 * math.sqrt(RACK_STIFFNESS * link_mass) * d3, referenceLength=d3,
            sheavesAxes=no_sheaves, sheavesRadii=[0.0, 0.0], regularizationForce=REGULARIZATION))
        self.mHouse = marker(self.bHouse)
        # swing: a torsional connector ground -> house about the vertical
        swing = mbs.AddObject(u.TorsionalSpringDamper(markerNumbers=[marker(self._ground), self.mHouse]))
        self._symbolic(swing, "springTorqueUserFunction", self._swing_torque, u)
        crowd = mbs.AddObject(u.CoordinateSpringDamper(markerNumbers=[mFixed, mCrowd]))
        self._symbolic(crowd, "springForceUserFunction", self._crowd_force, u)
        hoist = mbs.AddObject(u.CoordinateSpringDamper(markerNumbers=[mFixed, mWinch]))
        self._symbolic(hoist, "springForceUserFunction", self._hoist_force, u)
        # the dig resistance's torque on the handle: a torsional connector house -> saddle about the house's
        # y axis; the joint frame's z is the house's -y, the direction theta2 grows in
        to_minus_y = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
        framed = [mbs.AddMarker(u.MarkerBodyRigid(bodyNumber=body, localHT=exu.HT(rotation=to_minus_y, translation=local)))
                  for body, local in ((self.bHouse, [p["saddle_x"], 0.0, p["saddle_z"]]), (self.bSaddle, [0.0, 0.0, 0.0]))]
        dig = mbs.AddObject(u.TorsionalSpringDamper(markerNumbers=framed))
        self._symbolic(dig, "springTorqueUserFunction", self._handle_dig_torque, u)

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
        mbs.SetObjectParameter(self.rope, "dampingPerLength",
                               2.0 * p["rope_damping_ratio"] * math.sqrt(stiffness * suspended) * length)

    def _init_solver(self, internal_step: float) -> None:
        exu, p = self.exu, self.p
        theta1, k = p["theta1_start"], p["hoist_ratio"]
        self.settings = exu.SimulationSettings()
        ti = self.settings.timeIntegration
        ti.numberOfSteps = 1
        ti.endTime = internal_step
        ti.newton.useModifiedNewton = True
        # The trapezoidal rule (Newmark, beta 1/4, gamma 1/2) with index-2 constraints, not the generalized-alpha
        # method: it has no algorithmic accelerations beside the system's, so the system state (coordinates,
        # rates, accelerations) is all there is to save and restore (get_state); second order as well, and the
        # rope's own damping is physical. Its motion agrees with generalized-alpha (spectral radius 0.8) to
        # 1e-8 rad over a second of swinging (docs/plant-exudyn.md).
        alpha = ti.generalizedAlpha
        alpha.useNewmark, alpha.newmarkBeta, alpha.newmarkGamma = True, 0.25, 0.5
        alpha.useIndex2Constraints = True
        # Eigen's dense LU for the Newton matrix (73 x 73): a doStep of one internal step, which factorizes it once,
        # costs about half what it does with Exudyn's default dense solver (docs/plant-exudyn.md)
        self.settings.linearSolver.solverType = exu.LinearSolverType.EigenDense
        ti.verboseMode = 0
        self.settings.solution.file.write = False
        self.settings.solution.sensors.writePeriod = 1e9
        self.solver = exu.MainSolverImplicitSecondOrder()
        self.solver.InitializeSolver(self.mbs, self.settings)
        self.time = 0.0
        self.last_drum_speed = 0.0
        self.theta1 = theta1
        self.unwrapped_theta1 = theta1
        self.hoist_offset = k * (p["rope_reference"] - p["rope_variable_length_start"])

    # -- state: everything the next step depends on --------------------------------------------------------
    _OWN_STATE = ("time", "last_drum_speed", "theta1", "unwrapped_theta1", "locked", "payload_set")

    def _configurations(self):
        c = self.exu.ConfigurationType
        return {"current": c.Current, "start_of_step": c.StartOfStep}

    def get_state(self) -> dict:
        """The plant's state as plain numbers and lists (JSON keeps them exactly): Exudyn's system state
        (coordinates, rates, algebraic and data coordinates) and accelerations in the current and start-of-step
        configurations, the solver's time and step count, the brake's lock, the payload's mass, the inputs and
        the plant's own bookkeeping."""
        data, it = self.mbs.systemData, self.solver.it
        system = {name: {"state": [np.asarray(x, dtype=float).tolist() for x in data.GetSystemState(configuration=c)],
                         "accelerations": np.asarray(data.GetODE2Coordinates_tt(configuration=c), dtype=float).tolist()}
                  for name, c in self._configurations().items()}
        return {"system": system, "solver": [it.currentTime, it.startTime, it.currentStepIndex],
                "brake": [float(self.mbs.GetObjectParameter(self.brake, "offset")),
                          bool(self.mbs.GetObjectParameter(self.brake, "activeConnector"))],
                "inputs": dict(self.inputs), "own": {k: getattr(self, k) for k in self._OWN_STATE}}

    def set_state(self, state: dict) -> None:
        """Restore a get_state() of this plant (the same parameters): the next steps repeat the saved run's."""
        data, it = self.mbs.systemData, self.solver.it
        for name, c in self._configurations().items():
            saved = state["system"][name]
            data.SetSystemState([np.array(x, dtype=float) for x in saved["state"]], configuration=c)
            data.SetODE2Coordinates_tt(np.array(saved["accelerations"], dtype=float), configuration=c)
        it.currentTime, it.startTime, it.currentStepIndex = state["solver"]
        offset, locked = state["brake"]
        self.mbs.SetObjectParameter(self.brake, "offset", offset)
        self.mbs.SetObjectParameter(self.brake, "activeConnector", locked)
        self.inputs.update(state["inputs"])
        for key, value in state["own"].items():
            setattr(self, key, value)
        self.mbs.SetObjectParameter(self.bPayload, "mass", self.payload_set)

    # -- connector laws, recorded once as symbolic expressions (a connector's force opposes its coordinate) --
    def _swing_torque(self, rotation, angular_velocity):
        """The swing drive on the house: ratio (T_swing - friction(ratio w)); w the house's rate."""
        p, esym = self.p, self.exu.symbolic
        ratio = p["swing_ratio"]
        friction = _friction(ratio * angular_velocity, p["swing_coulomb"], p["swing_viscous"], p["friction_speed"],
                             esym.tanh)
        return -ratio * (self._symbols["swing_torque"] - friction)

    def _crowd_force(self, c, c_dot):
        """On the crowd coordinate c (d3 = d3_start - c): the crowd drive with its friction, the dig resistance
        against the crowd motion and the end stops."""
        p, esym, symbols = self.p, self.exu.symbolic, self._symbols
        d3, d3_dot = p["d3_start"] - c, -c_dot
        ratio = p["crowd_ratio"]
        force = ratio * (symbols["crowd_torque"] - _friction(ratio * d3_dot, p["crowd_coulomb"], p["crowd_viscous"],
                                                             p["friction_speed"], esym.tanh))
        force = force - symbols["dig_resistance"] * esym.tanh(d3_dot / p["dig_speed"])
        force = force + esym.IfThenElse(d3 < p["crowd_min"], p["stop_stiffness"] * (p["crowd_min"] - d3)
                                        - p["stop_damping"] * esym.min(d3_dot, 0.0), esym.Real(0.0))
        force = force - esym.IfThenElse(d3 > p["crowd_max"], p["stop_stiffness"] * (d3 - p["crowd_max"])
                                        + p["stop_damping"] * esym.max(d3_dot, 0.0), esym.Real(0.0))
        return force  # along d3, i.e. against c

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

    def _handle_dig_torque(self, rotation, theta2_dot):
        """The dig resistance at the bail pin against the handle's rotation, the rigid plant's law: the
        generalized force -dig d3 tanh(d3 theta2' / dig_speed) on theta2 (d3 as at the step's start: it moves
        less than a millimetre in a step)."""
        symbols = self._symbols
        d3 = symbols["d3"]
        return symbols["dig_resistance"] * d3 * self.exu.symbolic.tanh(d3 * theta2_dot / self.p["dig_speed"])

    def _house_omega(self):
        return float(self.mbs.GetNodeOutput(self.nHouse, self.exu.OutputVariableType.AngularVelocity)[2])

    def _crowd_state(self):
        out = self.exu.OutputVariableType
        rot = np.array(self.mbs.GetNodeOutput(self.nHandle, out.RotationMatrix)).reshape(3, 3)
        e = rot[:, 0]
        bail = np.array(self.mbs.GetNodeOutput(self.nHandle, out.Position))
        saddle = np.array(self.mbs.GetNodeOutput(self.nSaddle, out.Position))
        v = np.array(self.mbs.GetNodeOutput(self.nHandle, out.Velocity)) - np.array(self.mbs.GetNodeOutput(self.nSaddle, out.Velocity))
        return float((bail - saddle) @ e), float(v @ e), rot

    def _winch(self):
        out = self.exu.OutputVariableType
        return (float(np.ravel(self.mbs.GetNodeOutput(self.nWinch, out.Coordinates))[0]),
                float(np.ravel(self.mbs.GetNodeOutput(self.nWinch, out.Coordinates_t))[0]))

    # -- stepping ---------------------------------------------------------------------------------------
    def set_inputs(self, **values):
        for key, value in values.items():
            if key not in self.inputs:
                raise KeyError(key)
            self.inputs[key] = bool(value) if key == "hoist_brake" else (float(value) if math.isfinite(value) else 0.0)

    def step(self, h: float) -> None:
        """Advance by h [s] in internal steps: the inputs, the payload and the brake are set between steps.
        While the brake slips, one internal step at a time (the lock is decided after each); otherwise all of
        them in one ``SolveSteps`` call (a call costs about as much as three steps: the solver sets up the
        Newton iteration at the start of each)."""
        n = max(1, int(math.ceil(h / self.h - 1e-9)))
        dt = h / n
        mbs = self.mbs
        mass = max(1.0, self.inputs["payload_mass"])
        if abs(mass - self.payload_set) > 1e-9:
            mbs.SetObjectParameter(self.bPayload, "mass", mass)
            self.payload_set = mass
        if not self.inputs["hoist_brake"]:
            self.last_drum_speed = 0.0
            if self.locked:
                mbs.SetObjectParameter(self.brake, "activeConnector", False)
                self.locked = False
        symbols = self._symbols
        for name in ("swing_torque", "crowd_torque", "hoist_torque", "dig_resistance"):
            symbols[name].SetValue(self.inputs[name])
        symbols["d3"].SetValue(self._crowd_state()[0])  # moves a few mm in a step: < 0.1 % of the dig torque
        done = 0
        while done < n:
            slipping = self.inputs["hoist_brake"] and not self.locked
            symbols["braking"].SetValue(1.0 if slipping else 0.0)
            steps = 1 if slipping else n - done
            self._solve(steps, dt)
            done += steps
            if slipping:
                self._lock_when_stopped()

    def _solve(self, steps: int, dt: float) -> None:
        ti = self.settings.timeIntegration
        ti.numberOfSteps = steps
        ti.endTime = self.solver.it.endTime = self.time + steps * dt
        self.solver.it.currentStepSize = dt
        if not self.solver.SolveSteps(self.mbs, self.settings):
            raise RuntimeError(f"Exudyn did not converge at t = {self.time:.6g} s")
        self.time += steps * dt

    def _lock_when_stopped(self) -> None:
        """The brake locks the drum once it has stopped: its speed is small or has just changed sign."""
        w, w_dot = self._winch()
        speed = self.p["hoist_ratio"] * w_dot
        stopped = abs(speed) < self.p["brake_lock_speed"] or speed * self.last_drum_speed < 0.0
        self.last_drum_speed = speed
        if stopped:
            self.mbs.SetObjectParameter(self.brake, "offset", w)
            self.mbs.SetObjectParameter(self.brake, "activeConnector", True)
            self.locked = True

    def outputs(self) -> dict:
        p, mbs, out = self.p, self.mbs, self.exu.OutputVariableType
        rot_house = np.array(mbs.GetNodeOutput(self.nHouse, out.RotationMatrix)).reshape(3, 3)
        theta1 = math.atan2(rot_house[1, 0], rot_house[0, 0])
        self.unwrapped_theta1 += (theta1 - self.theta1 + math.pi) % (2 * math.pi) - math.pi
        self.theta1 = theta1
        d3, d3_dot, rot_h = self._crowd_state()
        e = rot_house.T @ rot_h[:, 0]
        theta2 = math.atan2(e[2], e[0])
        omega_rel = rot_house.T @ (np.array(mbs.GetNodeOutput(self.nHandle, out.AngularVelocity))
                                   - np.array(mbs.GetNodeOutput(self.nHouse, out.AngularVelocity)))
        bail = rot_house.T @ np.array(mbs.GetNodeOutput(self.nHandle, out.Position))
        n = np.array([-math.sin(theta2), math.cos(theta2)])
        dipper = bail[[0, 2]] + p["dipper_com_along"] * e[[0, 2]] + p["dipper_com_normal"] * n
        tension = float(mbs.GetObjectOutput(self.rope, out.ForceLocal))
        pin = np.array(mbs.GetObjectOutput(self.jSheave, out.ForceLocal))  # in the joint frame: house-fixed
        w, w_dot = self._winch()
        k = p["hoist_ratio"]
        return {
            "swing_motor_angle": p["swing_ratio"] * self.unwrapped_theta1, "crowd_motor_angle": p["crowd_ratio"] * d3,
            "hoist_motor_angle": k * w + self.hoist_offset,
            "swing_motor_speed": p["swing_ratio"] * self._house_omega(), "crowd_motor_speed": p["crowd_ratio"] * d3_dot,
            "hoist_motor_speed": k * w_dot,
            "theta1": self.unwrapped_theta1, "theta2": theta2, "d3": d3,
            "theta1_dot": self._house_omega(), "theta2_dot": float(-omega_rel[1]), "d3_dot": d3_dot,
            "dipper_x": float(dipper[0]), "dipper_z": float(dipper[1]),
            "rope_tension": tension, "rope_angle": rope_angle(p, (bail[0], bail[2])),
            # the joint reaction in the boom-plane frame (x to the cabin, y down), the sheave's weight tared
            "pin_force_x": float(-pin[0]), "pin_force_y": float(-pin[2] - p["sheave_mass"] * p["gravity"]),
            "payload_true": max(0.0, self.inputs["payload_mass"]), "brake_holding": self.locked,
            "rope_slack": tension <= 0.0,
        }
