"""Like units: the models (types) of the fleet and the distribution of their referred parameters."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path
from sqlalchemy import select

from backend.api.deps import CurrentReader, SessionDep
from backend.errors import PROBLEM
from backend.services.like_units import model_distribution
from contract.api.thermal import MODEL_PATTERN, ModelDistributionPublic, ModelsPublic, ModelSummaryPublic
from contract.errors import NotFound
from db.models import Actuator

__all__ = ["router"]

router = APIRouter(tags=["fleet"])

ModelPath = Annotated[str, Path(min_length=1, max_length=64, pattern=MODEL_PATTERN, examples=["EMA-L5-24V"])]


@router.get("/fleet/models", response_model=ModelsPublic)
def list_models(session: SessionDep, _: CurrentReader) -> ModelsPublic:
    """The models of the registry with their number of units and of outliers, by name."""
    rows = session.execute(
        select(Actuator.model, Actuator.outlier).where(Actuator.model.is_not(None)).order_by(Actuator.model)
    ).all()
    counts: dict[str, list[int]] = {}
    for model, outlier in rows:
        c = counts.setdefault(model, [0, 0])
        c[0] += 1
        c[1] += bool(outlier and outlier.get("outlier"))
    data = [ModelSummaryPublic(model=m, n_units=n, outliers=o) for m, (n, o) in counts.items()]
    return ModelsPublic(data=data, count=len(data))


@router.get("/fleet/models/{model}", response_model=ModelDistributionPublic, responses={404: PROBLEM})
def read_model(model: ModelPath, session: SessionDep, _: CurrentReader) -> ModelDistributionPublic:
    """Per referred parameter (at 20 C), the distribution over the model's units (median, robust
    scale Qn, quartiles, extremes), and each unit's value, robust z-score and outlier flag
    (|z| > 5 for some parameter, with at least 5 units)."""
    d = model_distribution(session, model)
    if d is None:
        raise NotFound(f"no actuator has model {model!r}; set it with PATCH /api/v1/actuators/{{id}}")
    return ModelDistributionPublic(**d)
