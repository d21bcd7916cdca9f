"""How the arms share the load: the distribution methods (:mod:`.distribution`, :mod:`.bounded`, one
entry point :mod:`.inverse`), the motor envelopes (:mod:`.envelope`), the dynamic load carrying
capacity (:mod:`.capacity`, :mod:`.capacity_curve`, :mod:`.report`) and weight tuning (:mod:`.weights`).

Imports :mod:`coop_dynamics.model.system` and :mod:`coop_dynamics.dynamics` only.
"""
