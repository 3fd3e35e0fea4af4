"""The base of the scenario's records: one frozen pydantic model and the ENU 3-vector, shared
by ``_format.py`` and the sections it re-exports from their own modules (``_lps_format.py``)."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["Record", "Vec3"]

Vec3 = Annotated[tuple[float, float, float], Field(description="(x, y, z) in the ENU frame")]


class Record(BaseModel):
    """A frozen record: unknown fields, infinities and NaN refused."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
