"""docs/ground-link-schema.json agrees with the payloads the code builds and accepts."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

from hypothesis import given, settings

from aaal_flight.ground.config import GroundLinkConfig
from aaal_flight.ground.link import GroundLink, LinkStats
from aaal_flight.ground.schema import CommandKind, Reason, command_payload, encode
from aaal_flight.ground.validator import CommandValidator

from .test_validator import CS, VS, mutated_commands, semantic_refusal

SCHEMA = json.loads((Path(__file__).resolve().parents[3] / "docs" /
                     "ground-link-schema.json").read_text())

TYPES = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}


def _type_ok(name: str, x: Any) -> bool:
    if name == "integer":
        return isinstance(x, int) and not isinstance(x, bool)
    if name == "number":
        return isinstance(x, int | float) and not isinstance(x, bool)
    return isinstance(x, TYPES[name])


def errors(node: dict[str, Any], x: Any, path: str = "$") -> list[str]:
    """The subset of JSON Schema 2020-12 that the ground-link schema uses."""
    if "$ref" in node:
        name = node["$ref"].removeprefix("#/$defs/")
        return errors(SCHEMA["$defs"][name], x, path)
    if "oneOf" in node:
        n_ok = sum(not errors(sub, x, path) for sub in node["oneOf"])
        return [] if n_ok == 1 else [f"{path}: matches {n_ok} of oneOf"]
    out: list[str] = []
    if "type" in node:
        names = node["type"] if isinstance(node["type"], list) else [node["type"]]
        if not any(_type_ok(n, x) for n in names):
            return [f"{path}: {x!r} is not {names}"]
    if "enum" in node and not any(x == e and type(x) is type(e) for e in node["enum"]):
        out.append(f"{path}: {x!r} not in enum")
    if isinstance(x, int | float) and not isinstance(x, bool):
        if "minimum" in node and x < node["minimum"]:
            out.append(f"{path}: below minimum")
        if "maximum" in node and x > node["maximum"]:
            out.append(f"{path}: above maximum")
    if isinstance(x, str):
        if len(x) < node.get("minLength", 0) or len(x) > node.get("maxLength", 1 << 30):
            out.append(f"{path}: bad length")
        if "pattern" in node and re.search(node["pattern"], x) is None:
            out.append(f"{path}: does not match {node['pattern']}")
    if isinstance(x, list):
        if len(x) < node.get("minItems", 0) or len(x) > node.get("maxItems", 1 << 30):
            out.append(f"{path}: bad item count")
        for i, item in enumerate(x):
            out += errors(node.get("items", {}), item, f"{path}[{i}]")
    if isinstance(x, dict):
        props = node.get("properties", {})
        out += [f"{path}: missing {k}" for k in node.get("required", []) if k not in x]
        if node.get("additionalProperties", True) is False:
            out += [f"{path}: extra {k}" for k in x if k not in props]
        for k, v in x.items():
            if k in props:
                out += errors(props[k], v, f"{path}.{k}")
        for k, sub in node.get("dependentSchemas", {}).items():
            if k in x:
                out += errors(sub, x, path)
    return out


def test_that_the_checker_itself_rejects_what_it_should() -> None:
    good = command_payload(1, "hold", session=CS, to=VS)
    assert errors(SCHEMA, good) == []
    assert errors(SCHEMA, {**good, "seq": 0}) and errors(SCHEMA, {**good, "cmd": "x"})
    assert errors(SCHEMA, {k: v for k, v in good.items() if k != "seq"})
    assert errors(SCHEMA, {**good, "token": "abc"})  # a token only goes with kill
    assert errors(SCHEMA, command_payload(2, "kill", "abc", session=CS, to=VS)) == []
    assert errors(SCHEMA, {**good, "session": "XY" * 8})


def test_that_enums_match_the_code() -> None:
    defs = SCHEMA["$defs"]
    assert defs["command_kind"]["enum"] == [k.value for k in CommandKind]
    assert defs["ack"]["properties"]["reason"]["enum"] == [r.code for r in Reason]
    assert set(defs["telemetry"]["properties"]["link"]["properties"]) == {
        f.name for f in dataclasses.fields(LinkStats)}


def test_that_every_payload_the_vehicle_sends_validates() -> None:
    link = GroundLink(GroundLinkConfig(), clock=lambda: 3.0, token_source=lambda: "feed")
    link.publish_telemetry({"q": 1, "e_p_m": [0.1, float("nan"), 2.0], "px4_mode": "OFFBOARD",
                            "armed": True, "battery_v": 15.9, "custom": {"x": 1}}, t_s=1.0)
    link.publish_event("abort", "geofence", {"margin_m": -0.2}, t_s=2.0)
    for seq, kind, token in ((1, "hold", None), (0, "", None), (1, "land", None),
                             (2, "kill", None), (3, "kill", "feed")):
        raw = encode(command_payload(seq, kind, token, session=CS, to=link.session)) if kind \
            else b"{"
        link.handle_command_payload(raw)
    payloads = [json.loads(p) for p in link._telemetry] + [json.loads(p) for _, p in
                                                            link._outbox]
    kinds = {p["type"] for p in payloads}
    assert kinds == {"telemetry", "event", "ack"}
    statuses = {p["status"] for p in payloads if p["type"] == "ack"}
    assert all(p["session"] == link.session for p in payloads if p["type"] == "ack")
    assert statuses == {"accepted", "refused", "confirm"}
    for p in payloads:
        assert errors(SCHEMA["$defs"][p["type"]], p) == [], p
        assert errors(SCHEMA, p) == [], p


@settings(max_examples=300, deadline=None)
@given(doc=mutated_commands)
def test_that_the_validator_refuses_exactly_what_the_schema_refuses(doc: dict[str, Any]) -> None:
    verdict = CommandValidator(lambda: "t", vehicle_session=VS).check(json.dumps(doc).encode(),
                                                                       0.0)
    schema_ok = errors(SCHEMA["$defs"]["command"], doc) == []
    # Past the schema, a valid kill with a token is refused for having no pending kill.
    assert schema_ok == (verdict.accepted or verdict.status.value == "confirm"
                         or semantic_refusal(doc, verdict)), (doc, verdict)
