"""Loading rows with their actuator: one query, or `NotFound` saying what is missing."""

from __future__ import annotations

from typing import Any, TypeVar

from sqlalchemy import ColumnElement, select
from sqlalchemy.orm import Session

from contract.errors import NotFound
from db.models import Actuator

__all__ = ["get_actuator", "with_actuator"]

Row = TypeVar("Row")


def get_actuator(session: Session, actuator_id: str) -> Actuator:
    """The actuator, or `NotFound` that says how to register it."""
    a = session.scalar(select(Actuator).where(Actuator.actuator_id == actuator_id))
    if a is None:
        raise NotFound(
            f"actuator {actuator_id!r} is not registered (POST /api/v1/actuators registers it)",
            actuator_id=actuator_id,
        )
    return a


def with_actuator(
    session: Session, model: type[Row], where: ColumnElement[bool], missing: str
) -> tuple[Row, Actuator]:
    """The one ``model`` row that ``where`` selects, joined to its actuator (``actuator_pk``).

    Raises
    ------
    NotFound
        With ``missing`` as its message when there is no such row.
    """
    pk: Any = model.actuator_pk  # type: ignore[attr-defined]
    row = session.execute(select(model, Actuator).join(Actuator, Actuator.id == pk).where(where)).first()
    if row is None:
        raise NotFound(missing)
    return row[0], row[1]
