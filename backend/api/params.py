"""The parameters of paths and queries of the REST API (FastAPI ``Path`` and ``Query``)."""

from __future__ import annotations

import uuid
from typing import Annotated

from fastapi import Path, Query

from contract.limits import INT32_MAX
from contract.vocabulary import ACTUATOR_ID_MAX, ACTUATOR_ID_PATTERN

__all__ = ["ActuatorIdPath", "ActuatorIdQuery", "AnalysisVersionQuery", "Offset", "RowId", "TestUid"]


ActuatorIdPath = Annotated[
    str,
    Path(min_length=1, max_length=ACTUATOR_ID_MAX, pattern=ACTUATOR_ID_PATTERN, examples=["EMA-0001"]),
]
ActuatorIdQuery = Annotated[
    str | None,
    Query(min_length=1, max_length=ACTUATOR_ID_MAX, pattern=ACTUATOR_ID_PATTERN, description="one actuator"),
]
RowId = Annotated[int, Path(ge=1, le=INT32_MAX)]
TestUid = Annotated[uuid.UUID, Path(description="the test's UUID")]
Offset = Annotated[int, Query(ge=0, le=INT32_MAX, description="rows to skip")]
AnalysisVersionQuery = Annotated[
    str | None,
    Query(
        min_length=1,
        max_length=16,
        pattern=r"^[0-9A-Za-z.]+$",
        description="only the tests analysed by this version of the method, e.g. 2",
    ),
]
