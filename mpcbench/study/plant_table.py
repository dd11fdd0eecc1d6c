"""A scenario's tables of the physical set-up beyond the airframe, validated before anything runs:
``plant`` with an external plant model (``plant.model``, a registered plant of the quadrotor:
its keys beside the fields of ``QuadrotorParams``; RotorPy's, ``docs/rotorpy.md``) and
``sensors`` (measurement noise,
delay and estimator, :class:`~mpcbench.model.sensors.SensorModel`)."""

from __future__ import annotations

from mpcbench.errors import MpcbenchError, StudyError
from mpcbench.study.schema import Scenario, external_plant_keys
from mpcbench.study.values import Ctx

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
    """A scenario's external plant (``plant.model``, one of the quadrotor's registered plants,
    :attr:`mpcbench.systems.quadrotor.Quadrotor.plants`) and its keys."""
    from mpcbench.systems.quadrotor import Quadrotor

    plants, plant = Quadrotor.plants, sc.plant
    names = ", ".join(f'"{n}"' for n in plants)
    if "model" not in plant:
        for k in sorted((external_plant_keys() - {"model"}) & set(plant)):
            ctx.fail(f"{key}.plant.{k}", f"a key only of plant.model = {names} (set model)")
        return
    model = plants.get(plant["model"]) if isinstance(plant["model"], str) else None
    if model is None:
        what = "; ".join(p.description for p in plants.values())
        ctx.fail(f"{key}.plant.model", f"{' or '.join(repr_ for repr_ in names.split(', '))} "
                                       f"(the quadrotor's plants: {what}; omit model for "
                                       f"mpcbench's own plant)", plant["model"])
        return
    for k in sorted((external_plant_keys() - {"model"} - model.keys) & set(plant)):
        ctx.fail(f"{key}.plant.{k}", f"no '{k}' with plant.model = \"{model.name}\"")
    try:
        model.validate(plant, sc.disturbance)
    except MpcbenchError as exc:  # "<key>: <what>" names a key of the plant table (or the
        msg = str(exc)           # disturbance); any other message is the table's
        head, sep, rest = msg.partition(": ")
        if sep and head == "disturbance":
            where = f"{key}.disturbance: {rest}"
        elif sep and head in model.keys | {"gravity"}:
            where = f"{key}.plant.{head}: {rest}"
        else:
            where = f"{key}.plant: {msg}"
        raise StudyError(f"{ctx.path}: {where}") from None
    if not model.installed():
        raise StudyError(f"{ctx.path}: {key}.plant.model: {model.name} needs the Python package "
                         f"'{model.distribution}', which is not installed: {model.install}")
