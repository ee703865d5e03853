"""A fault's severity, from its kind and size alone: ``critical`` at the service's limit.

The limits are the vocabulary's (``limit_pct`` of :mod:`detectors.vocabulary`, in the
contract's units), the prognosis's too, so "days to the limit" and "critical" speak of the same
line:

* tyre: a pressure drop of 20 % or more of the baseline's, UN Regulation No. 141's warning
  level for tyre-pressure monitoring systems (a tyre that low is one a car's own TPMS must
  flag);
* damper: 30 % or more of the damping lost. On the Zafira profile that takes the front-left
  wheel-hop damping ratio from 0.51 to 0.33 and the corner's peak suspension travel on a class
  C road at 60 km/h up by 13 % (27.8 to 31.5 mm), while the linear model's dynamic tyre load
  hardly moves (coefficient 0.209 to 0.208; ``model.simulate``, ``model.metrics``): the limit
  marks wear well past the identification's scatter (a few % a window), not a measured loss of
  grip, which a linear tyre model cannot show;
* spring: 25 % or more of the stiffness lost: the corner's static deflection under its load
  grows from 109 to 145 mm, 36 mm nearer the bump stop, the size of a broken coil rather than
  a tired spring.

Below its limit a fault is a ``warning``: real, worth a visit, not a reason to stop the car.
The size is the fault's estimate as stored (its central value, not its interval), so severity
changes with ``fault.updated`` as the estimate does.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

from detectors.vocabulary import BY_KIND

Severity = Literal["warning", "critical"]
SEVERITIES: tuple[Severity, ...] = ("warning", "critical")


def severity(kind: str, estimate: Mapping[str, float]) -> Severity:
    """``critical`` when the fault's size has reached its kind's limit (towards the limit's
    side: a drop of at least 20 %, a change of at most -30 % or -25 %), else ``warning``."""
    parameter = BY_KIND[kind]
    size = estimate.get(parameter.quantity)
    if size is None:
        return "warning"
    loss, limit = parameter.loss_sign * size, parameter.loss_sign * parameter.limit_pct
    return "critical" if loss >= limit else "warning"
