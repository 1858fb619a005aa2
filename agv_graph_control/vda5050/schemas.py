"""JSON schemas of the six VDA 5050 2.0 messages and their validation (pure Python, jsonschema).

Written from the VDA 5050 2.0 specification (section 6, "Messages"): every field the
specification marks as required is required here, with its type, range and enumeration;
optional fields are typed when present; unknown fields are allowed (the specification lets
manufacturers add their own). The ISO 8601 ``timestamp`` is checked by
`agv_graph_control.vda5050.protocol.parse_timestamp` (jsonschema checks ``format`` only with
extra packages).
"""

from __future__ import annotations

import functools

#: The message types (MQTT subtopics) of VDA 5050 2.0.
TOPICS = ("order", "instantActions", "state", "connection", "factsheet", "visualization")

_NUM = {"type": "number"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_INT0 = {"type": "integer", "minimum": 0}
_ANGLE = {"type": "number", "minimum": -3.14159265359, "maximum": 3.14159265359}

_HEADER_REQUIRED = ["headerId", "timestamp", "version", "manufacturer", "serialNumber"]
_HEADER = {
    "headerId": {"type": "integer", "minimum": 0},
    "timestamp": _STR,
    "version": {"type": "string", "pattern": r"^[0-9]+\.[0-9]+\.[0-9]+$"},
    "manufacturer": _STR,
    "serialNumber": _STR,
}

_ACTION_PARAMETER = {
    "type": "object", "required": ["key", "value"],
    "properties": {"key": _STR, "value": {"type": ["array", "boolean", "number", "string", "object"]}},
}
_ACTION = {
    "type": "object", "required": ["actionId", "actionType", "blockingType"],
    "properties": {
        "actionType": _STR, "actionId": _STR, "actionDescription": _STR,
        "blockingType": {"enum": ["NONE", "SOFT", "HARD"]},
        "actionParameters": {"type": "array", "items": _ACTION_PARAMETER},
    },
}
_NODE_POSITION = {
    "type": "object", "required": ["x", "y", "mapId"],
    "properties": {
        "x": _NUM, "y": _NUM, "theta": _ANGLE,
        "allowedDeviationXY": {"type": "number", "minimum": 0.0},
        "allowedDeviationTheta": {"type": "number", "minimum": 0.0, "maximum": 3.141592654},
        "mapId": _STR, "mapDescription": _STR,
    },
}
_CONTROL_POINT = {"type": "object", "required": ["x", "y"],
                  "properties": {"x": _NUM, "y": _NUM, "weight": {"type": "number", "minimum": 0}}}
_TRAJECTORY = {
    "type": "object", "required": ["degree", "knotVector", "controlPoints"],
    "properties": {
        "degree": {"type": "integer", "minimum": 1},
        "knotVector": {"type": "array", "items": {"type": "number", "minimum": 0, "maximum": 1}},
        "controlPoints": {"type": "array", "items": _CONTROL_POINT},
    },
}

ORDER = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "order", "type": "object",
    "required": _HEADER_REQUIRED + ["orderId", "orderUpdateId", "nodes", "edges"],
    "properties": {
        **_HEADER,
        "orderId": {"type": "string", "minLength": 1},
        "orderUpdateId": _INT0,
        "zoneSetId": _STR,
        "nodes": {"type": "array", "minItems": 1, "items": {
            "type": "object", "required": ["nodeId", "sequenceId", "released", "actions"],
            "properties": {"nodeId": {"type": "string", "minLength": 1}, "sequenceId": _INT0,
                           "nodeDescription": _STR, "released": _BOOL, "nodePosition": _NODE_POSITION,
                           "actions": {"type": "array", "items": _ACTION}}}},
        "edges": {"type": "array", "items": {
            "type": "object",
            "required": ["edgeId", "sequenceId", "released", "startNodeId", "endNodeId", "actions"],
            "properties": {"edgeId": {"type": "string", "minLength": 1}, "sequenceId": _INT0,
                           "edgeDescription": _STR, "released": _BOOL, "startNodeId": _STR,
                           "endNodeId": _STR, "maxSpeed": {"type": "number", "minimum": 0},
                           "maxHeight": _NUM, "minHeight": _NUM, "orientation": _ANGLE,
                           "orientationType": {"enum": ["GLOBAL", "TANGENTIAL"]}, "direction": _STR,
                           "rotationAllowed": _BOOL, "maxRotationSpeed": _NUM,
                           "length": {"type": "number", "minimum": 0}, "trajectory": _TRAJECTORY,
                           "actions": {"type": "array", "items": _ACTION}}}},
    },
}

INSTANT_ACTIONS = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "instantActions", "type": "object",
    "required": _HEADER_REQUIRED + ["actions"],
    "properties": {**_HEADER, "actions": {"type": "array", "items": _ACTION}},
}

_REFERENCES = {"type": "array", "items": {"type": "object", "required": ["referenceKey", "referenceValue"],
                                          "properties": {"referenceKey": _STR, "referenceValue": _STR}}}
_AGV_POSITION = {
    "type": "object", "required": ["x", "y", "theta", "mapId", "positionInitialized"],
    "properties": {"x": _NUM, "y": _NUM, "theta": _ANGLE, "mapId": _STR, "mapDescription": _STR,
                   "positionInitialized": _BOOL,
                   "localizationScore": {"type": "number", "minimum": 0.0, "maximum": 1.0},
                   "deviationRange": _NUM},
}
_VELOCITY = {"type": "object", "properties": {"vx": _NUM, "vy": _NUM, "omega": _NUM}}

STATE = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "state", "type": "object",
    "required": _HEADER_REQUIRED + ["orderId", "orderUpdateId", "lastNodeId", "lastNodeSequenceId",
                                    "nodeStates", "edgeStates", "driving", "actionStates",
                                    "batteryState", "operatingMode", "errors", "safetyState"],
    "properties": {
        **_HEADER,
        "orderId": _STR, "orderUpdateId": _INT0, "zoneSetId": _STR,
        "lastNodeId": _STR, "lastNodeSequenceId": _INT0,
        "driving": _BOOL, "paused": _BOOL, "newBaseRequest": _BOOL,
        "distanceSinceLastNode": _NUM,
        "operatingMode": {"enum": ["AUTOMATIC", "SEMIAUTOMATIC", "MANUAL", "SERVICE", "TEACHIN"]},
        "nodeStates": {"type": "array", "items": {
            "type": "object", "required": ["nodeId", "released", "sequenceId"],
            "properties": {"nodeId": _STR, "sequenceId": _INT0, "nodeDescription": _STR,
                           "nodePosition": _NODE_POSITION, "released": _BOOL}}},
        "edgeStates": {"type": "array", "items": {
            "type": "object", "required": ["edgeId", "sequenceId", "released"],
            "properties": {"edgeId": _STR, "sequenceId": _INT0, "edgeDescription": _STR,
                           "released": _BOOL, "trajectory": _TRAJECTORY}}},
        "agvPosition": _AGV_POSITION,
        "velocity": _VELOCITY,
        "loads": {"type": "array", "items": {"type": "object"}},
        "actionStates": {"type": "array", "items": {
            "type": "object", "required": ["actionId", "actionStatus"],
            "properties": {"actionId": _STR, "actionType": _STR, "actionDescription": _STR,
                           "actionStatus": {"enum": ["WAITING", "INITIALIZING", "RUNNING", "PAUSED",
                                                     "FINISHED", "FAILED"]},
                           "resultDescription": _STR}}},
        "batteryState": {"type": "object", "required": ["batteryCharge", "charging"],
                         "properties": {"batteryCharge": _NUM, "batteryVoltage": _NUM,
                                        "batteryHealth": {"type": "integer", "minimum": 0, "maximum": 100},
                                        "charging": _BOOL, "reach": _INT0}},
        "errors": {"type": "array", "items": {
            "type": "object", "required": ["errorType", "errorLevel"],
            "properties": {"errorType": _STR, "errorReferences": _REFERENCES, "errorDescription": _STR,
                           "errorLevel": {"enum": ["WARNING", "FATAL"]}}}},
        "information": {"type": "array", "items": {
            "type": "object", "required": ["infoType", "infoLevel"],
            "properties": {"infoType": _STR, "infoReferences": _REFERENCES, "infoDescription": _STR,
                           "infoLevel": {"enum": ["INFO", "DEBUG"]}}}},
        "safetyState": {"type": "object", "required": ["eStop", "fieldViolation"],
                        "properties": {"eStop": {"enum": ["AUTOACK", "MANUAL", "REMOTE", "NONE"]},
                                       "fieldViolation": _BOOL}},
    },
}

CONNECTION = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "connection", "type": "object",
    "required": _HEADER_REQUIRED + ["connectionState"],
    "properties": {**_HEADER, "connectionState": {"enum": ["ONLINE", "OFFLINE", "CONNECTIONBROKEN"]}},
}

VISUALIZATION = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "visualization", "type": "object",
    # The specification keeps every field of the visualization topic optional.
    "properties": {**_HEADER, "agvPosition": _AGV_POSITION, "velocity": _VELOCITY},
}

_ENUM_ACTION_SCOPES = {"enum": ["INSTANT", "NODE", "EDGE"]}
FACTSHEET = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "factsheet", "type": "object",
    "required": _HEADER_REQUIRED + ["typeSpecification", "physicalParameters", "protocolLimits",
                                    "protocolFeatures", "agvGeometry", "loadSpecification"],
    "properties": {
        **_HEADER,
        "typeSpecification": {
            "type": "object",
            "required": ["seriesName", "agvKinematic", "agvClass", "maxLoadMass", "localizationTypes",
                         "navigationTypes"],
            "properties": {"seriesName": _STR, "seriesDescription": _STR,
                           "agvKinematic": {"enum": ["DIFF", "OMNI", "THREEWHEEL"]},
                           "agvClass": {"enum": ["FORKLIFT", "CONVEYOR", "TUGGER", "CARRIER"]},
                           "maxLoadMass": {"type": "number", "minimum": 0},
                           "localizationTypes": {"type": "array", "items": _STR},
                           "navigationTypes": {"type": "array", "items": _STR}}},
        "physicalParameters": {
            "type": "object",
            "required": ["speedMin", "speedMax", "accelerationMax", "decelerationMax", "heightMax",
                         "heightMin", "width", "length"],
            "properties": {k: _NUM for k in ("speedMin", "speedMax", "accelerationMax", "decelerationMax",
                                             "heightMax", "heightMin", "width", "length")}},
        "protocolLimits": {
            "type": "object", "required": ["maxStringLens", "maxArrayLens", "timing"],
            "properties": {"maxStringLens": {"type": "object"}, "maxArrayLens": {"type": "object"},
                           "timing": {"type": "object", "required": ["minOrderInterval", "minStateInterval"],
                                      "properties": {"minOrderInterval": _NUM, "minStateInterval": _NUM,
                                                     "defaultStateInterval": _NUM,
                                                     "visualizationInterval": _NUM}}}},
        "protocolFeatures": {
            "type": "object", "required": ["optionalParameters", "agvActions"],
            "properties": {
                "optionalParameters": {"type": "array", "items": {
                    "type": "object", "required": ["parameter", "support"],
                    "properties": {"parameter": _STR, "support": {"enum": ["SUPPORTED", "REQUIRED"]},
                                   "description": _STR}}},
                "agvActions": {"type": "array", "items": {
                    "type": "object", "required": ["actionType", "actionScopes"],
                    "properties": {"actionType": _STR, "actionDescription": _STR,
                                   "actionScopes": {"type": "array", "items": _ENUM_ACTION_SCOPES},
                                   "resultDescription": _STR,
                                   "blockingTypes": {"type": "array",
                                                     "items": {"enum": ["NONE", "SOFT", "HARD"]}}}}}}},
        "agvGeometry": {"type": "object"},
        "loadSpecification": {"type": "object"},
    },
}

SCHEMAS = {"order": ORDER, "instantActions": INSTANT_ACTIONS, "state": STATE, "connection": CONNECTION,
           "factsheet": FACTSHEET, "visualization": VISUALIZATION}


@functools.lru_cache(maxsize=None)
def _validator(topic: str):
    import jsonschema

    cls = jsonschema.validators.validator_for(SCHEMAS[topic])
    cls.check_schema(SCHEMAS[topic])
    return cls(SCHEMAS[topic])


def schema_errors(topic: str, message) -> list[str]:
    """Every way ``message`` breaks the schema of ``topic``, as readable lines (empty: valid).

    Each line names the field (a JSON path such as ``nodes[0].sequenceId``) and what is wrong.
    """
    if topic not in SCHEMAS:
        raise KeyError(f"unknown VDA 5050 topic {topic!r}; topics: {', '.join(TOPICS)}")
    out = []
    for err in sorted(_validator(topic).iter_errors(message), key=lambda e: list(map(str, e.path))):
        path = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err.path).lstrip(".")
        out.append(f"{path or '(message)'}: {err.message}")
    return out
