"""The one vocabulary of what ridewatch monitors at a corner, and every spelling of it.

Each fault parameter is defined once, in :data:`FAULT_PARAMETERS`; every module and template
takes its names from here:

============== ====== ==================== ==================== ====================== ========
parameter      symbol fault kind           contract quantity    window columns         short
============== ====== ==================== ==================== ====================== ========
tyre_stiffness k_t    tyre_under_inflation pressure_drop_pct    tyre_stiffness_ratio   tyre
damper         c      damper_wear          damping_change_pct   damper_ratio           damper
spring         k      spring_weakening     stiffness_change_pct spring_ratio           spring
============== ====== ==================== ==================== ====================== ========

* ``symbol``: the attribute of :class:`model.parameters.VehicleParameters` the parameter scales
  (per corner, in :data:`model.parameters.CORNERS` order);
* ``kind``: the fault the contract reports (``GET .../faults``, webhooks, metrics);
* ``quantity``: the fault's size in the contract's units, % from the baseline: a tyre's
  pressure drop (positive when low) through k_t(p), or the change of damping or stiffness;
* window columns: the identified ratio to the profile's nominal value and its std
  (``analysis_windows``), ``<parameter>_ratio`` and ``<parameter>_ratio_std``;
* ``short``: how a person names the fault on the command line (``--fault tyre:35``), in the
  gateway simulator and the benchmarks;
* ``loss_sign``: the quantity of a loss of x % is ``loss_sign * x`` (a tyre 35 % low reads
  ``pressure_drop_pct`` +35, a damper that lost 30 % ``damping_change_pct`` -30);
* ``limit_pct``: the size the service calls critical, in the quantity's units
  (:mod:`detectors.prognosis` counts the days to it, :mod:`app.analysis.severity` grades by
  it): UN R141's tyre-pressure warning at 20 % low, damping -30 %, spring stiffness -25 %;
* ``changed``: what a person reads the size as a change of, ``changed`` ``change_pct(size)``
  % (a pressure drop of +35 % is a pressure change of -35 %).

The corner's two transfer-function peaks are named the same way: :data:`PEAKS` (``body``
~1 Hz, ``wheel_hop`` ~8-9 Hz) times :data:`PEAK_QUANTITIES`, columns ``<peak>_<quantity>``.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FaultParameter:
    """One monitored parameter of a corner and the fault it signals (module table)."""

    name: str
    symbol: str
    kind: str
    quantity: str
    short: str
    #: What a person reads: the fault, and its size's quantity.
    label: str
    quantity_label: str
    changed: str
    loss_sign: float
    limit_pct: float

    @property
    def ratio_column(self) -> str:
        """The window column of the identified ratio to nominal, ``<name>_ratio``."""
        return f"{self.name}_ratio"

    @property
    def ratio_std_column(self) -> str:
        return f"{self.name}_ratio_std"

    @property
    def quantity_std(self) -> str:
        """The estimate's key of the size's std, ``<quantity>_std``."""
        return f"{self.quantity}_std"

    def change_pct(self, size: float) -> float:
        """The change of :attr:`changed` a size in the quantity's units stands for, %."""
        return -self.loss_sign * size


TYRE = FaultParameter("tyre_stiffness", "k_t", "tyre_under_inflation", "pressure_drop_pct",
                      "tyre", "tyre under-inflation", "pressure drop", "pressure",
                      loss_sign=1.0, limit_pct=20.0)
DAMPER = FaultParameter("damper", "c", "damper_wear", "damping_change_pct", "damper",
                        "worn damper", "damping change", "damping",
                        loss_sign=-1.0, limit_pct=-30.0)
SPRING = FaultParameter("spring", "k", "spring_weakening", "stiffness_change_pct", "spring",
                        "weakened spring", "stiffness change", "stiffness",
                        loss_sign=-1.0, limit_pct=-25.0)
#: The fault parameters, in the order of the detectors' chains and every table.
FAULT_PARAMETERS: tuple[FaultParameter, ...] = (TYRE, DAMPER, SPRING)
BY_NAME = {p.name: p for p in FAULT_PARAMETERS}
BY_KIND = {p.kind: p for p in FAULT_PARAMETERS}
BY_SHORT = {p.short: p for p in FAULT_PARAMETERS}
BY_QUANTITY = {p.quantity: p for p in FAULT_PARAMETERS}
PARAMETER_NAMES = tuple(p.name for p in FAULT_PARAMETERS)
FAULT_KIND_NAMES = tuple(p.kind for p in FAULT_PARAMETERS)
QUANTITY_NAMES = tuple(p.quantity for p in FAULT_PARAMETERS)
SHORT_NAMES = tuple(p.short for p in FAULT_PARAMETERS)

#: The ratio the fit identifies besides the fault parameters (the load on the corner).
SPRUNG_MASS_RATIO = "sprung_mass_ratio"
#: Every identified ratio a window stores with its std, and the one stored without.
RATIO_COLUMNS = tuple(p.ratio_column for p in FAULT_PARAMETERS)

#: The corner's transfer-function peaks and what is identified of each.
PEAKS = ("body", "wheel_hop")
PEAK_QUANTITIES = ("frequency_hz", "damping_ratio")


def peak_column(peak: str, quantity: str) -> str:
    """The window column of a peak's quantity: ``wheel_hop_frequency_hz``."""
    return f"{peak}_{quantity}"


#: The peak columns a window and a baseline hold, ``<peak>_<quantity>``.
PEAK_COLUMNS = tuple(peak_column(peak, q) for peak in PEAKS for q in PEAK_QUANTITIES)
#: The unit of each peak quantity, and of each peak column (frequencies first).
PEAK_UNITS = {"frequency_hz": "Hz", "damping_ratio": "1"}
PEAK_COLUMN_UNITS = {peak_column(peak, q): unit for q, unit in PEAK_UNITS.items()
                     for peak in PEAKS}
