"""Component metadata, as PX4 serves it: a "general" JSON listing the metadata types, and the
parameter metadata JSON in PX4's schema (what QGroundControl and MAVSDK read to learn each
parameter's meaning, unit, range and default), both generated from the parameter table that
docs/parameters.md is generated from (autopilot.mavlink.param_table), served over MAVLink FTP
and advertised by COMPONENT_METADATA / COMPONENT_INFORMATION (answers to
MAV_CMD_REQUEST_MESSAGE).

URIs are `mftp://etc/extras/<file>` (PX4's folder; no leading slash after mftp://, as PX4's);
the files are plain JSON (PX4 serves .json.xz; the .xz copies are served too, for a client
that asks for them, but plain JSON is what every client reads without an xz decoder). Each
URI comes with the file's CRC32 (MAVLink's crc32, as PX4's generate_crc.py), which clients use
to cache.
"""

from __future__ import annotations

import json
import lzma
import re
from dataclasses import dataclass
from functools import cached_property

from autopilot.mavlink.ftp import Tree, crc32_mavlink
from autopilot.mavlink.param_table import TABLE, ParamDef

COMP_METADATA_TYPE_GENERAL = 0
COMP_METADATA_TYPE_PARAMETER = 1
FOLDER = "etc/extras"
GENERAL_NAME = "component_general.json"
PARAMETER_NAME = "parameters.json"

GROUPS = {
    ("autopilot", "flight"): "Flight",
    ("autopilot", "loop"): "Loop",
    ("autopilot", "estimator"): "Estimator",
    ("autopilot", "controller"): "Controller",
    ("autopilot", "streams"): "Streams",
    ("autopilot", "failsafe"): "Failsafe",
    ("autopilot", "geofence"): "Geofence",
    ("autopilot", "mission"): "Mission",
    ("control", "ft"): "Finite-time controller",
    ("control", "pid"): "PID controller",
    ("control", "smc"): "SMC controller",
    ("control", "vehicle"): "Vehicle model",
    ("control", "limits"): "Limits",
}


def _value_labels(d: ParamDef) -> list[dict]:
    """PX4's `values` list: bools Disabled/Enabled, string choices by index, numeric choices
    labelled from a doc like 'NAV_DLL_ACT: 0 disabled, 1 hold, 2 return' where it has them."""
    if d.kind == "bool":
        return [{"value": 0, "description": "Disabled"}, {"value": 1, "description": "Enabled"}]
    if not d.choices:
        return []
    if isinstance(d.choices[0], str):
        return [{"value": i, "description": c} for i, c in enumerate(d.choices)]
    labels = dict(re.findall(r"(?:^|[:,]\s*)(-?\d+) ([^,]+)", d.doc))
    return [{"value": int(c), "description": labels.get(str(c), str(c)).strip()} for c in d.choices]


def parameter_entry(d: ParamDef) -> dict:
    """One parameter in PX4's parameter metadata schema."""
    is_float = d.kind == "float"
    num = float if is_float else int
    flight = "restart" if d.reboot else ("yes" if d.in_flight else "no (on the ground only)")
    long_desc = f"Field {d.key}; settable in flight: {flight}."
    if d.exclusive_min and d.min is not None:
        long_desc += f" Must be above {d.min:g}."
    e: dict = {
        "name": d.name,
        "type": "Float" if is_float else "Int32",
        "default": num(d.default),
        "group": GROUPS.get((d.root, d.path[0]), d.path[0].title()),
        "category": "Standard",
        "shortDesc": d.doc,
        "longDesc": long_desc,
    }
    if d.unit:
        e["units"] = d.unit
    if d.min is not None:
        e["min"] = num(d.min)
    if d.max is not None:
        e["max"] = num(d.max)
    if d.reboot:
        e["rebootRequired"] = True
    values = _value_labels(d)
    if values:
        e["values"] = values
    return e


def parameter_json(table: tuple[ParamDef, ...] = TABLE) -> bytes:
    doc = {"version": 1, "parameters": [parameter_entry(d) for d in table]}
    return json.dumps(doc, sort_keys=True).encode()


@dataclass
class ComponentMetadata:
    """The metadata files of the autopilot component and what COMPONENT_METADATA says."""

    table: tuple[ParamDef, ...] = TABLE
    vendor: str = "quadsil"
    model: str = "quadsil autopilot"

    @cached_property
    def parameters(self) -> bytes:
        return parameter_json(self.table)

    @cached_property
    def general(self) -> bytes:
        doc = {
            "version": 1,
            "vendorName": self.vendor,
            "modelName": self.model,
            "metadataTypes": [
                {
                    "type": COMP_METADATA_TYPE_PARAMETER,
                    "uri": f"mftp://{FOLDER}/{PARAMETER_NAME}",
                    "fileCrc": crc32_mavlink(self.parameters),
                }
            ],
        }
        return json.dumps(doc, sort_keys=True).encode()

    @property
    def general_uri(self) -> str:
        return f"mftp://{FOLDER}/{GENERAL_NAME}"

    @property
    def general_crc(self) -> int:
        return crc32_mavlink(self.general)

    def serve(self, tree: Tree) -> None:
        """Put the files (and .xz copies) into an FTP tree under /etc/extras."""
        for name, data in ((GENERAL_NAME, self.general), (PARAMETER_NAME, self.parameters)):
            tree.add_file(f"{FOLDER}/{name}", data)
            tree.add_file(f"{FOLDER}/{name}.xz", lzma.compress(data, preset=6))
