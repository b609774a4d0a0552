"""Limit cycles of smooth autonomous models by Newton shooting, one concept per file:

- `phase_condition`: where phase zero is (`AbstractPhaseCondition`, `MaximumOf`, `Section`);
- `result`: the result type (`LimitCycle`);
- `problem`: the problem set-up (`ShootingOptions`, whether the model is autonomous);
- `newton`: the shooting core (Newton on the period map, period free or fixed);
- `flow`: the integrations (one period, the variational equation, the global-error estimate);
- `guess`: the first guess (transient, crossings of the phase condition);
- `shooting`: the Newton shooting, the cycle's samples and its derivative rule;
- `verify`: the verification of SUCCESS (closure at the minimal period, the trivial multiplier);
- `find`: the verb `find_limit_cycle`.
"""

from .find import find_limit_cycle as find_limit_cycle
from .flow import stiff_solver as stiff_solver
from .phase_condition import AbstractPhaseCondition as AbstractPhaseCondition
from .phase_condition import MaximumOf as MaximumOf
from .phase_condition import Section as Section
from .result import PRC_NORM_TOL as PRC_NORM_TOL
from .result import LimitCycle as LimitCycle
from .verify import TRIVIAL_TOL as TRIVIAL_TOL
