"""Settings as declarative tables (no rclpy): one `Setting` per parameter, with its type, unit,
range, default, run-time flag and doc line. From a table come the ROS parameter descriptors
(ros_node), the validation (Setting.check, one range per setting), the command-line options that
set a node's parameter, and the docs' parameter tables (fivebar_bringup.settings_doc).

Parameter sources of a node (`parameter_sources`, `effective`): the `--params-file` files and
`-p [node:]name:=value` assignments of its `--ros-args`, applied **in argument order, the later
winning**, as `ros2 run` users expect (rclpy alone lets a node-specific file section beat any
wildcard assignment, so a later `-p name:=value` was silently ignored). Within one file a
section naming the node beats a wildcard section, as in rclpy. Section keys follow the ROS 2
rules: `/**` any namespace, `*` one token, a key without a leading `/` is in the root namespace.
"""
from __future__ import annotations

import array
import difflib
import math
import re
from dataclasses import dataclass, field

from .errors import ParameterError

KINDS = ("float", "int", "bool", "str", "floats")

# names every ROS 2 node may be given besides its own
ROS_STANDARD = ("use_sim_time", "start_type_description_service")
ROS_STANDARD_PREFIXES = ("qos_overrides.",)


@dataclass(frozen=True)
class Setting:
    """One parameter: type, unit, valid range, default and whether it may change at run time."""

    name: str
    kind: str                       # float | int | bool | str | floats
    default: object
    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False           # lo itself excluded
    choices: tuple | None = None
    length: int | None = None       # floats: how many
    dynamic: bool = False
    optional: bool = False          # may be left unset (default None)
    allow_inf: bool = False         # float: +inf accepted (robot.k: rigid joints)
    cli: str | None = field(default=None, compare=False)   # the option that sets it, if any

    def valid_text(self) -> str:
        if self.kind == "bool":
            return "true or false"
        if self.choices is not None:
            return f"one of {list(self.choices)}"
        what = {"float": "a finite number", "int": "an integer", "str": "a string",
                "floats": f"{self.length or 'a list of'} finite numbers"}[self.kind]
        if self.lo is not None:
            what += f" {'>' if self.lo_open else '>='} {self.lo:g}"
        if self.hi is not None:
            what += f"{' and' if self.lo is not None else ''} <= {self.hi:g}"
        return what

    def check(self, value, where: str = ""):
        """The value in its Python type; ParameterError naming the parameter, the range and
        `where` it came from."""
        def bad():
            raise ParameterError(f"parameter '{self.name}' = {value!r}{where} is "
                                 f"invalid: must be {self.valid_text()}")
        if value is None:
            if self.optional:
                return None
            bad()
        if self.kind == "bool":
            if not isinstance(value, bool):
                bad()
            return value
        if self.kind == "str":
            if not isinstance(value,
                              str) or (self.choices is not None and value not in self.choices):
                bad()
            return value
        seq = isinstance(value, (list, tuple, array.array))
        vals = list(value) if self.kind == "floats" and seq else [value]
        if self.kind == "floats" and (not seq or
                                      (self.length is not None and len(vals) != self.length)):
            bad()
        if self.kind != "floats" and seq:
            bad()
        for v in vals:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                bad()
            if math.isinf(v) and not (self.allow_inf and v > 0):
                bad()
            if self.kind == "int" and not float(v).is_integer():
                bad()
            if self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo)):
                bad()
            if self.hi is not None and v > self.hi:
                bad()
        if self.kind == "floats":
            return tuple(float(v) for v in vals)
        return int(value) if self.kind == "int" else float(value)

    def doc_range(self) -> str:
        """The valid range as the docs' tables show it."""
        if self.kind in ("bool", "str") and self.choices is None:
            return "true, false" if self.kind == "bool" else "string"
        if self.choices is not None:
            return ", ".join(str(c) for c in self.choices)
        lo = "" if self.lo is None else f"{'(' if self.lo_open else '['}{self.lo:g}"
        hi = "" if self.hi is None else f"{self.hi:g}]"
        if not lo and not hi:
            rng = "any"
        else:
            rng = f"{lo or '(-inf'}, {hi or 'inf)'}"
        if self.kind == "floats":
            rng = f"{self.length or 'n'} x {rng}"
        return rng


def by_name(*tables) -> dict:
    """{name: Setting} of one or more tables; ValueError if a name is defined twice."""
    out = {}
    for t in tables:
        for s in t:
            if s.name in out and out[s.name] != s:
                raise ValueError(f"setting {s.name!r} is defined twice, differently")
            out[s.name] = s
    return out


def nearest(name: str, known) -> str | None:
    """The known name closest to a misspelt one (None when nothing is close)."""
    hit = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return hit[0] if hit else None


def is_standard(name: str) -> bool:
    return name in ROS_STANDARD or name.startswith(ROS_STANDARD_PREFIXES)


# ---- parameter sources: files and -p assignments, in argument order --------------------------

@dataclass
class Section:
    """Parameters of one section of one source: `pattern` the node-name key ('/**', '/ns/node',
    or the node of a `-p node:name:=value`), `where` for messages."""

    pattern: str
    values: dict
    where: str
    origin: str = ""        # the file, or "-p": sections of one file share it


def flatten(d, prefix=""):
    """Nested parameter mappings as flat dotted names (drive: {coulomb: ..} -> drive.coulomb)."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _yaml_loader():
    """A safe YAML loader that also reads `!!python/tuple` as a list: launch_ros writes the
    parameters of a launch file's Node actions so, and rcl reads them."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass
    Loader.add_constructor("tag:yaml.org,2002:python/tuple",
                           lambda loader, node: loader.construct_sequence(node))
    return Loader


def file_sections(path) -> list:
    """The node sections of a ROS 2 parameter file, in file order; ParameterError when it is not
    one (both `/ns/node:` and nested `/ns: node:` forms)."""
    import yaml
    try:
        with open(path) as f:
            doc = yaml.load(f, Loader=_yaml_loader()) or {}
    except OSError as e:
        raise ParameterError(f"cannot read the parameter file {path}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise ParameterError(f"the parameter file {path} is not valid YAML: "
                             f"{' '.join(str(e).split())}") from None
    if not isinstance(doc, dict):
        raise ParameterError(f"the parameter file {path} must hold a mapping")
    out = []

    def walk(prefix, body):
        for key, sub in body.items():
            name = f"{prefix}/{key}" if prefix else str(key)
            if key == "ros__parameters":
                if not isinstance(sub, (dict, type(None))):
                    raise ParameterError(f"section {prefix!r} of {path}: ros__parameters must "
                                         f"be a mapping")
                out.append(Section(prefix, flatten(sub or {}),
                                   f" (in section '{prefix}' of {path})", str(path)))
            elif isinstance(sub, dict):
                walk(name.replace("//", "/"), sub)
            else:
                raise ParameterError(f"section {name!r} of {path} is not a node section with "
                                     f"ros__parameters (a ROS 2 parameter file: '/**:' or "
                                     f"'node_name:', then 'ros__parameters:')")
    walk("", doc)
    return out


def parameter_sources(argv) -> list:
    """Sections of every parameter source in `argv`'s --ros-args, in argument order."""
    import yaml
    out, ros, i = [], False, 0
    argv = list(argv or ())
    while i < len(argv):
        a = argv[i]
        if a == "--ros-args":
            ros = True
        elif a == "--":
            ros = False
        elif ros and a == "--params-file" and i + 1 < len(argv):
            out.extend(file_sections(argv[i + 1]))
            i += 1
        elif ros and a in ("-p", "--param") and i + 1 < len(argv):
            text = argv[i + 1]
            name, sep, value = text.partition(":=")
            if sep:
                node, colon, pname = name.rpartition(":")
                try:
                    v = yaml.safe_load(value) if value != "" else ""
                except yaml.YAMLError:
                    v = value
                out.append(Section(node if colon else "/**", {pname: v}, f" (from -p {text})"))
            i += 1
        i += 1
    return out


def _pattern_regex(pattern: str):
    key = pattern if pattern.startswith("/") else "/" + pattern
    parts = [p for p in key.split("/") if p]
    rx = ""
    for p in parts:
        if p == "**":
            rx += r"(/[^/]+)*"
        else:
            rx += "/" + re.escape(p).replace(r"\*", "[^/]+")
    return re.compile(rx + "$")


def matches(pattern: str, fqn: str) -> bool:
    """Whether a section key applies to the node of fully qualified name `fqn`."""
    return bool(_pattern_regex(pattern).match(fqn))


def is_specific(pattern: str, node_name: str) -> bool:
    """A section that names the node (its last token), not one for every node."""
    last = [p for p in pattern.split("/") if p]
    return bool(last) and last[-1] == node_name


def effective(sources, fqn: str) -> dict:
    """{name: (value, where)} for the node `fqn`: the sources in order, the later winning; within
    one file a section naming the node beats a wildcard section."""
    node = fqn.rsplit("/", 1)[-1]
    out, file_of = {}, {}
    for sec in sources:
        if not matches(sec.pattern, fqn):
            continue
        spec = is_specific(sec.pattern, node)
        src = sec.origin or sec.where
        for k, v in sec.values.items():
            prev = file_of.get(k)
            if prev is not None and prev[0] == src and prev[1] and not spec:
                continue            # same file: a wildcard does not replace the node's section
            out[k] = (v, sec.where)
            file_of[k] = (src, spec)
    return out


def check_sources(sources, fqn: str, table: dict) -> dict:
    """The node's effective values, each checked against its Setting: ParameterError for a bad
    value (naming its source), or for a key of a section naming this node that is not one of
    its settings (naming the nearest one). Keys of wildcard sections that the node does not
    know are other nodes' (`fivebar_bringup` checks those against every node's table)."""
    node = fqn.rsplit("/", 1)[-1]
    for sec in sources:
        if not (matches(sec.pattern, fqn) and is_specific(sec.pattern, node)):
            continue
        for k in sec.values:
            if k not in table and not is_standard(k):
                near = nearest(k, table)
                raise ParameterError(f"unknown parameter '{k}'{sec.where} for {fqn}"
                                     + (f": did you mean '{near}'?" if near else ""))
    values = {}
    for k, (v, where) in effective(sources, fqn).items():
        if k in table:
            values[k] = table[k].check(v, where)
    return values
