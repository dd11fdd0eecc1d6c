"""A scenario's tables of the physical set-up beyond the airframe, validated before anything runs:
``plant`` with an external plant model (``model = "rotorpy"``: the keys beside the fields of
``QuadrotorParams``, ``ROTORPY_KEYS``, ``docs/rotorpy.md``) and ``sensors`` (measurement noise,
delay and estimator, :class:`~mpcbench.model.sensors.SensorModel`)."""

from __future__ import annotations

from mpcbench.errors import MpcbenchError, StudyError
from mpcbench.study.schema import ROTORPY_KEYS, Scenario
from mpcbench.study.values import Ctx, number

__all__ = ["sensor_table", "validate_plant_model", "validate_sensors"]


def sensor_table(ctx: Ctx, key: str, scenario: dict) -> dict:
    """The scenario's ``sensors`` table (``{}`` without one)."""
    sensors = scenario.get("sensors", {})
    if not isinstance(sensors, dict):
        ctx.fail(f"{key}.sensors", "a table of sensor settings", sensors)
    return dict(sensors)


def validate_sensors(ctx: Ctx, key: str, sensors: dict) -> None:
    from mpcbench.model.sensors import SensorModel

    try:
        SensorModel.from_dict(sensors)
    except (MpcbenchError, TypeError, ValueError) as exc:
        raise StudyError(f"{ctx.path}: {key}.sensors: {exc}") from None


def validate_plant_model(ctx: Ctx, key: str, sc: Scenario) -> None:
    """The keys of an external plant model (``plant.model = "rotorpy"``)."""
    plant = sc.plant
    if "model" not in plant:
        for k in sorted(ROTORPY_KEYS & set(plant)):
            ctx.fail(f"{key}.plant.{k}", "a key only of plant.model = \"rotorpy\" (set model)")
        return
    if plant["model"] != "rotorpy":
        ctx.fail(f"{key}.plant.model", "\"rotorpy\" (RotorPy's Multirotor; omit model for "
                                       "mpcbench's own plant)", plant["model"])
    for k in ("aero", "motor_dynamics"):
        if k in plant and not isinstance(plant[k], bool):
            ctx.fail(f"{key}.plant.{k}", "true or false", plant[k])
    if "dt" in plant:
        number(ctx, f"{key}.plant.dt", plant["dt"], positive=True)
    if sc.disturbance.get("name", "none") != "none":
        ctx.fail(f"{key}.disturbance", "\"none\" with plant.model = \"rotorpy\" (give the "
                                       "plant a wind instead)", sc.disturbance.get("name"))
    if "gravity" in plant and plant["gravity"] != 9.81:
        ctx.fail(f"{key}.plant.gravity", "9.81 (RotorPy's, fixed) with plant.model = \"rotorpy\"",
                 plant["gravity"])
    wind = plant.get("wind", {"name": "none"})
    if not isinstance(wind, dict):
        ctx.fail(f"{key}.plant.wind", "a table { name = \"constant\" | \"sinusoid\" | "
                                      "\"dryden\", ... }", wind)
    from mpcbench.model.rotorpy_plant import RotorpyPlant

    try:
        RotorpyPlant._check_wind(wind)
    except MpcbenchError as exc:
        raise StudyError(f"{ctx.path}: {key}.plant: {exc}") from None
    try:
        import rotorpy  # noqa: F401
    except ImportError:
        raise StudyError(f"{ctx.path}: {key}.plant.model: RotorPy is not installed (pip install "
                         f"'mpcbench[rotorpy]')") from None
