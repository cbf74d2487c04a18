"""API schemas of temperature referral and like units: coefficients, referred parameters, models."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from contract.limits import ALPHA_COPPER, BETA_NDFEB, COEFFICIENT_RANGES

__all__ = [
    "CoefficientEstimatePublic",
    "ModelDistributionPublic",
    "ModelName",
    "ModelSummaryPublic",
    "ModelUnitPublic",
    "ModelsPublic",
    "OutlierPublic",
    "ParameterDistributionPublic",
    "ReferredPublic",
    "ThermalModel",
    "ThermalPublic",
]

MODEL_PATTERN = r"^[A-Za-z0-9._:+ -]+$"

ModelName = Annotated[
    str,
    Field(
        min_length=1,
        max_length=64,
        pattern=MODEL_PATTERN,
        description="the actuator's model (type): units of one model are compared with each other",
        examples=["EMA-L5-24V"],
    ),
]


def _in_range(name: str) -> Any:
    lo, hi = COEFFICIENT_RANGES[name]

    def check(v: float) -> float:
        if not lo <= v <= hi:
            raise ValueError(f"must be in [{lo}, {hi}] 1/K (the physical range), got {v}")
        return v

    return Annotated[
        float,
        Field(strict=True, allow_inf_nan=False, json_schema_extra={"minimum": lo, "maximum": hi}),
        AfterValidator(check),
    ]


AlphaR = _in_range("alpha_R")
BetaK = _in_range("beta_K")


class ThermalModel(BaseModel):
    """An actuator's temperature coefficients [1/K]; a missing one keeps the material's value."""

    model_config = ConfigDict(extra="forbid")
    alpha_R: AlphaR = Field(  # type: ignore[valid-type]
        default=ALPHA_COPPER,
        description="resistance: R(T) = R20 (1 + alpha_R (T - 20)); copper 0.00393; range 0.002 to 0.006",
    )
    beta_K: BetaK = Field(  # type: ignore[valid-type]
        default=BETA_NDFEB,
        description="Kt(T) = Ke(T) = K20 (1 + beta_K (T - 20)); NdFeB -0.0012; range -0.004 to 0",
    )


class ReferredPublic(BaseModel):
    """The parameters of a test with a temperature, referred to 20 C."""

    temperature_c: float = Field(description="the test's temperature [C]")
    temperature_std_k: float = Field(description="its standard uncertainty, propagated [K]")
    parameters: dict[str, float] = Field(description="at 20 C [SI]")
    std: dict[str, float] = Field(description="their std, with the temperature's [SI]")


class CoefficientEstimatePublic(BaseModel):
    """A coefficient fitted from the actuator's baseline tests (R or Kt against temperature)."""

    value: float
    std: float
    material: float = Field(description="the material's value it is compared with [1/K]")
    n_tests: int
    span_k: float = Field(description="temperature span of the tests [K]")
    far_from_material: bool = Field(
        description="more than 4 std and 25 % from the material's value: a sensor reading the wrong "
        "place, or a winding with a hot spot"
    )


class ThermalPublic(BaseModel):
    """The coefficients in use and those estimated from the actuator's own tests."""

    alpha_R: float
    beta_K: float
    source: str = Field(description="'material' (copper and NdFeB) or 'actuator' (set by a maintainer)")
    estimated: dict[str, CoefficientEstimatePublic | None] | None = Field(
        default=None,
        description="alpha_R and beta_K fitted from the baseline tests with a temperature (each null: "
        "fewer than 3 such tests or a span under 10 K); null in the fleet list (read the actuator)",
    )


class OutlierPublic(BaseModel):
    """The actuator against the other units of its model."""

    outlier: bool = Field(description="|robust z| above the threshold for some parameter")
    parameters: list[str] = Field(description="the parameters for which it is an outlier")
    z: dict[str, float] = Field(description="robust z-score per referred parameter")
    n_units: int = Field(description="units of the model with a value")
    threshold: float


class ModelSummaryPublic(BaseModel):
    model: str
    n_units: int
    outliers: int


class ModelsPublic(BaseModel):
    data: list[ModelSummaryPublic]
    count: int


class ParameterDistributionPublic(BaseModel):
    """One referred parameter over a model's units [SI]."""

    n: int = Field(description="units with a value")
    median: float
    scale: float = Field(description="robust scale: Qn, at least a floor relative to the median")
    q25: float
    q75: float
    min: float
    max: float


class ModelUnitPublic(BaseModel):
    """One unit of a model: its value (the median of its last accepted tests, at 20 C), its robust
    z-score per parameter and whether it is an outlier of its model."""

    actuator_id: str
    status: str
    value: dict[str, float] | None = Field(description="per parameter [SI]; null before its first test")
    z: dict[str, float]
    outlier: bool
    outlier_parameters: list[str]


class ModelDistributionPublic(BaseModel):
    """Per referred parameter, the distribution over a model's units, and each unit's z-score.

    A unit's value is the median of its last 5 accepted tests, referred to 20 C."""

    model: str
    n_units: int
    n_with_values: int
    outlier_threshold: float
    min_units: int
    parameters: dict[str, ParameterDistributionPublic] = Field(
        description="per parameter: n, median, scale (robust: Qn), q25, q75, min, max [SI]"
    )
    units: list[ModelUnitPublic] = Field(
        description="actuator_id, status, value, z, outlier, outlier_parameters per unit"
    )
