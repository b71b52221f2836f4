"""The drivers' own configuration types: a CAN channel and the checks a measured value must pass (pydantic, frozen)."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Channel(Strict):
    name: str
    interface: str
    channel: str | int
    fd: bool = False
    bitrate: Annotated[int, Field(gt=0)] = 1_000_000
    data_bitrate: Annotated[int, Field(gt=0)] | None = None
    options: dict[str, object] = Field(default_factory=dict)   # passed to can.Bus as keyword arguments
    messages: Annotated[list[str], Field(min_length=1)]          # DBC messages carried on this channel

    @model_validator(mode="after")
    def _fd(self) -> Channel:
        if self.data_bitrate is not None and not self.fd:
            raise ValueError("data_bitrate is only meaningful with fd: true")
        return self


class Checks(Strict):
    """What a measured value must be to be used (hil.drivers.endpoints.SensorChecks)."""

    tension_min: Annotated[float, Field(allow_inf_nan=False)] = -10.0
    tension_max: PositiveFloat = 500.0
    frozen_ticks: Annotated[int, Field(ge=2)] = 50
    drum_speed_max: PositiveFloat = 60.0
    rejects_to_stop: Annotated[int, Field(ge=1)] = 3
    joint_error_max: PositiveFloat = 1.0
    saturated_ticks_max: Annotated[int, Field(ge=1)] = 100

    @model_validator(mode="after")
    def _range(self) -> Checks:
        if self.tension_min >= self.tension_max:
            raise ValueError("tension_min must be below tension_max")
        return self


