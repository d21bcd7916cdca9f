"""How the system moves: each arm by the recursive Gibbs-Appell formulation (:mod:`.gibbs_appell`),
the object by Newton-Euler (:mod:`.object_dynamics`), the closed chain (:mod:`.closed_chain`), the
compiled kernel of all three (:mod:`.kernel`), forward simulation (:mod:`.simulation`) and the
closed-chain inverse kinematics of an object path (:mod:`.trajectory`).

Imports :mod:`coop_dynamics.model.system` only.
"""
