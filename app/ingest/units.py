"""Sensor units of the gateway protocol and their conversion to the stored units.

Stored units: accelerometer m/s^2 (``m/s2``), tyre pressure kPa (fluctuation
about the mean), speed km/h. Charge samples (``pC``) are converted with the
node's registered sensitivity S::

    a [m/s^2] = q [pC] / S [pC/(m/s^2)]
    p [kPa]   = q [pC] / S [pC per 0.1 MPa] * 100 [kPa per 0.1 MPa]
"""

from __future__ import annotations

from model.parameters import G_MS2

STORED_UNIT = {"accelerometer": "m/s2", "tyre_pressure": "kPa", "speed": "km/h"}
#: Multiplier from each accepted non-charge unit to the stored unit.
UNIT_FACTOR = {
    "accelerometer": {"m/s2": 1.0, "g": G_MS2},
    "tyre_pressure": {"kPa": 1.0, "bar": 100.0},
    "speed": {"km/h": 1.0, "m/s": 3.6},
}
CHARGE_UNIT = "pC"
#: Stored units per unit of sensitivity denominator: 1 m/s^2; 0.1 MPa = 100 kPa.
STORED_PER_SENSITIVITY_UNIT = {"accelerometer": 1.0, "tyre_pressure": 100.0}
ACCEPTED_UNITS = {sensor: tuple(factors) + ((CHARGE_UNIT,) if sensor in
                                            STORED_PER_SENSITIVITY_UNIT else ())
                  for sensor, factors in UNIT_FACTOR.items()}


class UnitError(ValueError):
    """A unit the sensor does not send, or pC without a registered sensitivity."""


def factor_to_stored(sensor: str, unit: str, sensitivity: float | None) -> float:
    """The multiplier taking samples in ``unit`` to the sensor's stored unit."""
    if unit not in ACCEPTED_UNITS[sensor]:
        raise UnitError(f"{sensor} samples come in {', '.join(ACCEPTED_UNITS[sensor])}, "
                        f"not {unit!r}")
    if unit != CHARGE_UNIT:
        return UNIT_FACTOR[sensor][unit]
    if sensitivity is None:
        raise UnitError("samples in pC need the node's sensitivity, and none is registered")
    return STORED_PER_SENSITIVITY_UNIT[sensor] / sensitivity
