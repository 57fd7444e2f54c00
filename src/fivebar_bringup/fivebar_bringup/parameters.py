"""Every node's settings in one place (no rclpy): the tables each node declares, the check of a
parameter file against all of them (a key no node knows, in any section form), and the docs'
parameter tables (docs/parameters.md is generated: `python -m fivebar_bringup.parameters`)."""
from __future__ import annotations

import sys

from fivebar_common.errors import ParameterError
from fivebar_common.settings import by_name, file_sections, is_specific, is_standard, nearest
from fivebar_dynamics.settings import DRIVE, DYNAMICS, ROBOT
from fivebar_planner.settings import GOAL, PLAN, STREAM
from fivebar_sim.settings import SETTINGS as DRIVE_HOST

# node name -> ((table title, settings), ...): what the node declares
NODE_TABLES = {
    "joint_sim_node": (("the drives", DRIVE_HOST), ("robot.*", ROBOT), ("drive.*", DRIVE)),
    "dynamics_node": (("the feedforward", DYNAMICS), ("robot.*", ROBOT), ("drive.*", DRIVE)),
    "planner_node": (("the plan", PLAN), ("the setpoint stream", STREAM),
                     ("goals at run time", GOAL), ("robot.*", ROBOT)),
}


def node_settings(node: str) -> dict:
    """{name: Setting} of everything the node declares."""
    return by_name(*(t for _, t in NODE_TABLES[node]))


def check_file(path) -> None:
    """ParameterError unless every key of every section of a parameter file is a setting of a
    node the section applies to (a section naming one of our nodes: that node's; a wildcard
    section: any of them), with a value that setting accepts."""
    for sec in file_sections(path):
        named = [n for n in NODE_TABLES if is_specific(sec.pattern, n)]
        last = [p for p in sec.pattern.split("/") if p][-1:] or [""]
        if not named and last[0] not in ("*", "**"):
            continue                    # another node's section: not ours to judge
        tables = [node_settings(n) for n in (named or NODE_TABLES)]
        known = {k: t[k] for t in tables for k in t}
        for k, v in sec.values.items():
            if is_standard(k):
                continue
            if k not in known:
                near = nearest(k, known)
                whose = named[0] if named else "any fivebar node"
                raise ParameterError(f"unknown parameter '{k}'{sec.where}: not a parameter of "
                                     f"{whose}" + (f"; did you mean '{near}'?" if near else ""))
            known[k].check(v, sec.where)


def _default(s) -> str:
    v = s.default
    if v is None:
        return "unset"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v) + "]"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def markdown() -> str:
    """docs/parameters.md: a table per node and concept, generated from the settings tables."""
    out = ["# Parameters", "",
           "Generated from the settings tables (`python -m fivebar_bringup.parameters > "
           "docs/parameters.md`); `test_settings` holds this file, `config/*.yaml` and the "
           "nodes' descriptors to the tables. `ros2 param describe` shows the same per node.",
           "",
           "Sources apply in argument order, the later winning (`--params-file` files and "
           "`-p [node:]name:=value`); within one file a section naming the node beats a "
           "wildcard section. Every section form ROS accepts (`/**`, `/**/node`, `node`, "
           "`/ns/node`) is validated the same way: a bad value or an unknown key of a section "
           "naming the node stops it with status 2 and names the file, the section and the "
           "nearest known key.", ""]
    seen = set()
    for node, tables in NODE_TABLES.items():
        for title, table in tables:
            key = id(table)
            heading = f"## {title} ({node})" if key not in seen else None
            if heading is None:
                continue
            seen.add(key)
            users = [n for n, ts in NODE_TABLES.items() if any(t is table for _, t in ts)]
            out += [f"## {title}: {', '.join(f'`{u}`' for u in users)}", "",
                    "| parameter | type | default | unit | valid | run time | meaning |",
                    "|---|---|---|---|---|---|---|"]
            for s in table:
                out.append(f"| `{s.name}` | {s.kind} | {_default(s)} | {s.unit or '-'} | "
                           f"{s.doc_range()} | {'dynamic' if s.dynamic else 'read-only'} | "
                           f"{s.description.replace('|', '/')} |")
            out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    sys.stdout.write(markdown())
