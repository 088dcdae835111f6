"""The browser app's websocket messages: one JSON object per message, each validated before use.

Client to server (``type`` names the message; every other key is listed, nothing else is allowed):

==================  =============================================================================
``hand``            ``x``: the handle in the robot frame [m] (``null``: let go), ``seq``: a counter,
                    ``t``: the client's clock [ms] (echoed for latency)
``start_trial``     ``controller``: VS, FL, OL or FR; ``start``: a start's name; ``refine``: record
                    the motion after a tunnel exit and teach it (Algorithm 1)
``stop_trial``      end the running trial (outcome ``stopped``); ``void``: in a study, the trial did
                    not happen as the protocol says (not recorded; the participant does it again)
``demonstrate``     start a demonstration from ``start`` in free mode (ends at the goal)
``reset_model``     forget every demonstration and refinement: back to the scene's own
``box_add``         ``name``, ``kind``, ``min``, ``max``: a new box
``box_update``      ``index``, ``min``, ``max``: move or resize a box
``box_delete``      ``index``
``study_start``     ``participant``: a code (letters, digits, ``-``, ``_``; case-insensitive);
                    starts or resumes
``study_trial``     the study's next trial (the protocol picks the condition)
``study_leave``     leave study mode (the participant can resume with the same code)
``questionnaire``   ``study``: the study's id; ``condition``: the condition it answers for; ``ratings`` (the six NASA-TLX
                    sub-scales, 0-100), ``pairs`` (15 choices), ``gq`` (Q1-Q3, each 0, 1.25, 2.5,
                    3.75 or 5, after a guided condition; ``null`` after free mode)
``preference``      ``study``: the study's id; ``preferred``: VS, FL, OL or FR
``take_control``    a watching page takes the controls (between trials; the other page is told)
``ping``            ``t``: echoed in a ``pong``
==================  =============================================================================

A message that is not JSON, too large, of an unknown type, with a missing, extra or out-of-range
field gets an ``error`` reply naming the problem; the connection and the server go on.
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, Strict, TypeAdapter, ValidationError, field_validator

from ..errors import UserError
from ..study.questionnaires import GQ_VALUES, TLX_PAIRS, TLX_SCALES
from ..study.tables import CONDITIONS

__all__ = ["COORD_LIMIT", "MAX_FRAME_BYTES", "MAX_MESSAGE_BYTES", "MESSAGE_TYPES", "ProtocolError", "parse_message"]

MAX_MESSAGE_BYTES = 16_384
"""The largest message accepted [bytes] (the largest legitimate one, a questionnaire, is < 1 kB); a larger
one gets an error reply and the connection goes on, up to :data:`MAX_FRAME_BYTES`."""
MAX_FRAME_BYTES = 1_048_576
"""The largest frame the server reads at all (the websocket's limit): beyond it the connection is closed (1009)."""
COORD_LIMIT = 10.0
"""Coordinates beyond this many metres from the origin are refused (a scene is a table top)."""

Condition = Literal["VS", "FL", "OL", "FR"]
Name = Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")]
Label = Annotated[str, Field(min_length=1, max_length=40, pattern=r"^[A-Za-z0-9 _.()-]+$")]


def _finite(v: float) -> float:
    if not math.isfinite(v) or abs(v) > COORD_LIMIT:
        raise UserError(f"must be a finite coordinate within {COORD_LIMIT:g} m, got {v!r}")
    return v


Coord = Annotated[list[Annotated[float, Strict()]], Field(min_length=2, max_length=3)]
"""A position: 2 or 3 numbers (strict: ``true`` is not 1 m, ``"0.1"`` is not a number)."""


class _Message(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=False)


class _Vectors(_Message):
    @field_validator("x", "min", "max", check_fields=False)
    @classmethod
    def _coords(cls, v):
        if v is not None:
            for c in v:
                _finite(c)
        return v


class Hand(_Vectors):
    type: Literal["hand"]
    x: Coord | None
    seq: Annotated[int, Strict(), Field(ge=0, le=2**53)] = 0
    t: Annotated[float, Field(allow_inf_nan=False)] = 0.0


class StartTrial(_Message):
    type: Literal["start_trial"]
    controller: Condition
    start: Name = "default"
    refine: Annotated[bool, Strict()] = False


class StopTrial(_Message):
    type: Literal["stop_trial"]
    void: Annotated[bool, Strict()] = False


class Demonstrate(_Message):
    type: Literal["demonstrate"]
    start: Name = "default"


class ResetModel(_Message):
    type: Literal["reset_model"]


class BoxAdd(_Vectors):
    type: Literal["box_add"]
    name: Label = "obstacle"
    kind: Literal["wall", "ground", "obstacle", "target"] = "obstacle"
    min: Coord
    max: Coord


class BoxUpdate(_Vectors):
    type: Literal["box_update"]
    index: Annotated[int, Field(ge=0, lt=1000)]
    min: Coord
    max: Coord


class BoxDelete(_Message):
    type: Literal["box_delete"]
    index: Annotated[int, Field(ge=0, lt=1000)]


class StudyStart(_Message):
    type: Literal["study_start"]
    participant: Name


class StudyTrial(_Message):
    type: Literal["study_trial"]


class StudyLeave(_Message):
    type: Literal["study_leave"]


Rating = Annotated[float, Strict(), Field(ge=0, le=100, multiple_of=5, allow_inf_nan=False)]
"""A NASA-TLX rating: 0-100 in its 21 gradations (steps of 5); a number, not ``"50"`` or ``true``."""
StudyId = Annotated[str, Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")]


class Questionnaire(_Message):
    type: Literal["questionnaire"]
    study: StudyId
    condition: Condition
    ratings: dict[str, Rating]
    pairs: Annotated[list[Annotated[str, Strict()]], Field(min_length=len(TLX_PAIRS), max_length=len(TLX_PAIRS))]
    gq: Annotated[list[Annotated[float, Strict()]], Field(min_length=3, max_length=3)] | None

    @field_validator("ratings")
    @classmethod
    def _six(cls, v):
        if set(v) != set(TLX_SCALES):
            raise UserError(f"needs exactly the sub-scales {list(TLX_SCALES)}, got {sorted(v)}")
        return v

    @field_validator("pairs")
    @classmethod
    def _pairs(cls, v):
        for k, ((a, b), c) in enumerate(zip(TLX_PAIRS, v, strict=True), start=1):
            if c not in (a, b):
                raise UserError(f"pair {k} compares {a} and {b}; {c!r} is neither")
        return v

    @field_validator("gq")
    @classmethod
    def _gq(cls, v):
        for q, x in enumerate(v or (), start=1):
            if x not in GQ_VALUES:
                raise UserError(f"Q{q} must be one of {list(GQ_VALUES)}, got {x!r}")
        return v


class Preference(_Message):
    type: Literal["preference"]
    study: StudyId
    preferred: Condition


class TakeControl(_Message):
    type: Literal["take_control"]


class Ping(_Message):
    type: Literal["ping"]
    t: Annotated[float, Field(allow_inf_nan=False)]


_TYPES = (
    Hand,
    StartTrial,
    StopTrial,
    Demonstrate,
    ResetModel,
    BoxAdd,
    BoxUpdate,
    BoxDelete,
    StudyStart,
    StudyTrial,
    StudyLeave,
    Questionnaire,
    Preference,
    TakeControl,
    Ping,
)
MESSAGE_TYPES = tuple(t.model_fields["type"].annotation.__args__[0] for t in _TYPES)
"""Every message type a client may send."""
_ADAPTER: TypeAdapter = TypeAdapter(Annotated[Union[_TYPES], Field(discriminator="type")])  # noqa: UP007 - a runtime union of the tuple
assert set(CONDITIONS) == {"VS", "FL", "OL", "FR"}


class ProtocolError(UserError):
    """A message the server refuses; the text says why (it is sent back to the client)."""


def parse_message(raw: str | bytes) -> BaseModel:
    """Validate one client message; raises :class:`ProtocolError` with a one-line reason."""
    if len(raw) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message of {len(raw)} bytes refused (at most {MAX_MESSAGE_BYTES})")
    try:
        data = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ProtocolError(f"not JSON: {exc}") from exc
    except RecursionError:
        raise ProtocolError("not a message: JSON nested too deeply") from None
    if not isinstance(data, dict):
        raise ProtocolError(f"a message is a JSON object, got {type(data).__name__}")
    kind = data.get("type")
    if kind not in MESSAGE_TYPES:
        raise ProtocolError(f"unknown message type {kind!r}; expected one of {list(MESSAGE_TYPES)}")
    try:
        return _ADAPTER.validate_python(data)
    except ValidationError as exc:
        problems = []
        for err in exc.errors()[:3]:
            where = "".join(f" #{p + 1}" if isinstance(p, int) else f".{p}" for p in err["loc"][1:]).lstrip(".") or "message"
            problems.append(f"{where}: {err['msg']}")
        raise ProtocolError(f"bad '{kind}' message: " + "; ".join(problems)) from exc
