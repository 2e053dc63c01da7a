"""Trajectory optimisation of posture shifts: the least upper-limb effort any stimulation could achieve.

Seed 002's maps are static ("the maps were developed using static information
only"); this package asks the dynamic question.  For a shift of the centre of
mass between two postures over a given time, it finds the muscle excitations
*and* the shoulder forces that move the standing model with the least
upper-limb (UL) effort.  The shoulder forces are free here, so the simulator's
UL PD law is one particular choice of them: the optimum is the effort floor of
every controller performing the same shift on the same model -- up to two
caveats: IPOPT finds a local optimum (the study checks it from two different
initial guesses), and the CoM must stay within ``com_tolerance`` of the
commanded ramp (a controller that tracks worse does a looser task).

The optimal control problem (:class:`PostureShiftProblem` declares it,
:func:`solve_posture_shift` solves it and returns a :class:`PostureShiftSolution`):

* states: NLP coordinates ``z`` (base xyz, base rpy, 14 joint angles), Pinocchio
  velocity ``v``, muscle activations; controls: excitations in [0, 1] and the two
  3-D shoulder forces (ground frame, at the shoulder frames' origins); algebraic
  variables: accelerations ``dv/dt`` and the two sole wrenches (LOCAL sole frames).
* dynamics: implicit constrained dynamics, both soles welded to their floor
  placements, on the model the simulator integrates (:mod:`posturemap.simulation`):

      rnea(z, v, dv/dt) - tau_muscle - tau_passive - sum J_sole^T lambda - sum J_shoulder^T F = 0
      a_sole + Kd v_sole - Kp log6(oMsole^-1 oMtarget) = 0        (each sole, 6-D)
      dz/dt = T(z)^-1 v,   da/dt = De Groote 2016 activation dynamics

  RNEA and the weld rows come from :mod:`posturemap.model.dynamics_sym` (tested against
  Pinocchio); the Baumgarte gains default to the simulator's (Kp 2500, Kd 100), so
  the continuous-time model is the one ``constraintDynamics`` integrates there.
  Muscles: :class:`posturemap.muscles.hill.MuscleSet` (Hill, force-length and
  force-velocity); passive joint moments: the simulator's
  :class:`~posturemap.muscles.passive.PassiveJoints` about its neutral posture.
* transcription: direct collocation on a uniform mesh or one given as interval fractions
  (``mesh``; :func:`refine_mesh` builds one adaptively), controls piecewise linear;
  trapezoidal for ``z`` and ``v``, backward Euler for the activations (their time
  constants, 15-60 ms, are shorter than a mesh interval, and backward Euler is
  L-stable: no zig-zag; ``activation_scheme="trapezoidal"`` is available).
* boundary conditions: the start posture at rest (``z = z_start``, ``v = 0``), the
  end posture's 8 independent coordinates at rest (the closed chain has 20 - 12 =
  8 degrees of freedom: the end conditions are imposed on the projections of
  ``z - z_end``, ``v`` and ``dv/dt`` onto the tangent space of the constraint
  manifold at ``z_end``, so the constraints keep full rank while the welds fix the
  rest); with ``rest_at_ends`` also zero tangent acceleration and activations
  equal to excitations (static equilibrium, steady state) at both ends.
* CoM: ``hold_before`` s at the start CoM, a linear ramp (seed 002's straight-line
  shift) over ``duration``, ``hold_after`` s at the end CoM, followed within
  ``com_tolerance`` (m, per axis) at every interior node; or only the end points
  (``com_tracking="endpoints"``).
* objective (:class:`TrajOptWeights`): ``w_effort * mean UL effort`` (the
  simulator's measure: sum over both shoulders of the Euclidean norm of the force,
  smoothed as ``sqrt(|F|^2 + eps^2) - eps`` for the NLP; the reported effort is
  exact) ``+ w_excitation * mean sum e^2 + w_activation * mean sum a^2`` and two
  small regularisers, ``w_acceleration * mean |dv/dt|^2`` and ``w_force_rate *
  mean |dF/dt|^2``, against the violent motions and force jumps an unregularised
  optimum uses to save a little effort.
* solver: IPOPT (MUMPS) with the exact Hessian of the Lagrangian -- block
  diagonal in the node-major variable order, assembled from one per-node SX
  Hessian mapped over the nodes, and the constraint Jacobian likewise from one
  per-node Jacobian (both checked against CasADi's automatic ones in the tests);
  or L-BFGS (``hessian="limited-memory"``).  A solver object is built once per
  problem family (physics, mesh, options) with the boundary data as parameters.

Mesh check: :func:`mesh_convergence` halves the interval and reports the change of
the optimum.  Replay: :func:`replay_open_loop` integrates the optimal excitations
and shoulder forces (interpolated as the transcription assumes) with the
simulator's own right-hand side (``ClosedChainDynamics.evaluate``: Pinocchio's
``constraintDynamics``) and reports the gap to the optimal trajectory interval by
interval (the transcription's defect), over the whole horizon open loop (standing
is unstable: the gap grows), and with a PD on the deviation.

Static holds (:func:`solve_static_hold`): the same objective at rest, at a given
posture (convex) or with the posture free at a CoM target; with them
:func:`protocol_lower_bound` composes seed 002's 30-s protocol from holds and the
two optimal ramps.  Dynamic activation map (:mod:`posturemap.control.dynamic_map`,
re-exported here): optimal activations fitted to CoM position (seed 002's cubic
basis) and velocity (linear terms), run as a controller.

The package may import the layers below it: infra to feedback.  Modules (each imports only those listed before it):

* :mod:`.problem` -- :class:`PostureShiftProblem`, :class:`TrajOptWeights`, :class:`TrajOptError`, :func:`grid_posture`
* :mod:`.physics` -- one node's CasADi physics (:func:`node_physics`, :func:`activation_rate_expr`)
* :mod:`.transcription` -- the collocation NLP and its exact Jacobian and Hessian
* :mod:`.solution` -- :class:`PostureShiftSolution` and its file format
* :mod:`.static_hold` -- :func:`solve_static_hold`
* :mod:`.guesses` -- :func:`quasi_static_guess`, :func:`guess_from_simulation`, :func:`guess_from_solution`,
  :func:`guess_from_reversed`
* :mod:`.solve` -- :func:`solve_posture_shift`, :func:`map_multipliers` (warm starts)
* :mod:`.mirror`, :mod:`.mesh`, :mod:`.replay`, :mod:`.composition` -- what is done with solutions
"""

from ..control.dynamic_map import (DYNAMIC_MAP_SCHEMA, DynamicActivationFollower, DynamicActivationMap,
                                   DynamicMapError, fit_dynamic_activation_map)
from .composition import ProtocolTiming, com_velocities, protocol_lower_bound, shift_endpoint
from .guesses import guess_from_reversed, guess_from_simulation, guess_from_solution, quasi_static_guess
from .mesh import mesh_convergence, objective_by_interval, refine_mesh
from .mirror import mirror_solution
from .physics import FORCE_SCALE, MOMENT_SCALE, activation_rate_expr, model_dynamics, node_physics
from .problem import DEFAULT_BAUMGARTE_KP, PostureShiftProblem, TrajOptError, TrajOptWeights, grid_posture
from .replay import replay_open_loop
from .solution import SCHEMA, SCHEMA_VERSION, PostureShiftSolution
from .solve import IPOPT_DEFAULTS, WARM_START_OPTIONS, map_multipliers, solve_posture_shift
from .static_hold import solve_static_hold, static_hold_solver

__all__ = [
    "SCHEMA", "SCHEMA_VERSION", "FORCE_SCALE", "MOMENT_SCALE", "DEFAULT_BAUMGARTE_KP", "TrajOptError", "TrajOptWeights",
    "PostureShiftProblem", "grid_posture", "model_dynamics", "activation_rate_expr", "node_physics",
    "PostureShiftSolution", "quasi_static_guess", "guess_from_reversed", "guess_from_simulation", "guess_from_solution", "IPOPT_DEFAULTS",
    "WARM_START_OPTIONS", "solve_posture_shift", "map_multipliers", "mirror_solution", "mesh_convergence",
    "objective_by_interval", "refine_mesh", "static_hold_solver", "solve_static_hold", "replay_open_loop",
    "DYNAMIC_MAP_SCHEMA", "DynamicActivationMap", "DynamicMapError", "fit_dynamic_activation_map",
    "DynamicActivationFollower", "shift_endpoint", "ProtocolTiming", "protocol_lower_bound", "com_velocities",
]
