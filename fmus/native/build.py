"""Build the native FMI 2.0 co-simulation FMUs: C99, libc and libm only, no Python inside.

Called by ``python build_fmu.py [NAME ...]`` (:mod:`cosim.fmu_build`), where NAME may be any of
:data:`NATIVE`; the twins are built first where missing or stale. Each native FMU has a pythonfmu twin whose
variables it takes over unchanged: :func:`build_native` reads the twin's finished
``modelDescription.xml`` (built by ``cosim.fmu_build``) and

* generates ``fmu_variables.h``, the C table of every variable (name, value reference, type,
  causality, variability, start value) and the check each value must pass, which it finds by
  probing the twin's Python class with test values (NaN, −1, 0, integers), so nothing is
  retyped;
* writes the native ``modelDescription.xml``: the twin's, with its own modelIdentifier, GUID
  and generation tool, needsExecutionTool="false", and ``<SourceFiles>`` (FMI 2.0's source-code
  FMU);
* compiles ``binaries/linux64/<id>.so`` with the system C compiler (``$CC`` or ``cc``;
  ``-std=c99 -O3``, no fast-math, no contraction into fused multiply-adds, symbols hidden but
  the fmi2 functions) and checks with ``readelf -d`` that it needs libc and libm only, and with
  ``nm -D`` that it exports the FMI 2.0 co-simulation functions;
* cross-compiles ``binaries/win64/<id>.dll`` with mingw-w64 (``x86_64-w64-mingw32-gcc``) where
  it is installed, and checks its export table (``x86_64-w64-mingw32-objdump -p``);
* packs ``sources/`` with every C source and header (the shared FMI layer, the model, the
  controller core with ``fmu_controller/sdp_ipm.c``, the generated header), flat, so that
  ``cc -shared -fPIC sources/*.c -lm`` builds it anywhere;
* validates the FMU with ``fmpy.validation.validate_fmu``; a build with a problem fails.

An FMU is rebuilt only when its twin's model description, the C sources, this script or the
compiler changed (``clean``: always).
"""

from __future__ import annotations

import hashlib
import importlib
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from xml.etree import ElementTree as ET

from plant_models.timing import TIME_TOL

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
FMI2 = HERE / "fmi2"
#: The controller core: every .c and .h of this folder (mhhinf.h, mhhinf.c, lmi_data.h, ...).
CORE = HERE / "controller"
#: The interior-point method, shared with the Python controller (fmu_controller/ipm.py).
SDP_IPM = ROOT / "fmu_controller" / "sdp_ipm.c"

#: The FMI 2.0 functions a co-simulation FMU exports (common and co-simulation parts).
FMI2_FUNCTIONS = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate", "fmi2FreeInstance",
    "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2Reset", "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal",
    "fmi2SetInteger", "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives",
    "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus",
    "fmi2GetBooleanStatus", "fmi2GetStringStatus",
)
#: Shared libraries a native FMU may need (readelf -d NEEDED), and DLLs on Windows.
ALLOWED_NEEDED = frozenset({"libc.so.6", "libm.so.6"})
ALLOWED_DLLS = frozenset({"kernel32.dll", "msvcrt.dll"})
#: Compiler flags: C99, optimised, IEEE arithmetic as Python's (no fast-math, no FMA contraction).
CFLAGS = ("-std=c99", "-O3", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Wextra", "-pedantic")
MINGW = "x86_64-w64-mingw32-gcc"
#: Exported by the DLL besides the fmi2 functions: sdp_ipm.c marks its entry point dllexport on
#: Windows for the Python extension it also builds (harmless to an FMI host).
WIN64_ALSO_EXPORTED = frozenset({"sdp_ipm_solve"})
MINGW_OBJDUMP = "x86_64-w64-mingw32-objdump"


class NativeBuildError(Exception):
    """A step of a native build failed; the message says which and why."""


@dataclass(frozen=True)
class NativeSpec:
    """A native FMU: its modelIdentifier, its pythonfmu twin (FMU name, Python module and class)
    and the C sources of its model (besides the shared layer in fmi2/)."""

    name: str
    twin: str
    module: str
    sources: Callable[[], list[Path]]
    config_map: bool = False  # generate fmu_config_map.h: the parameters onto mh_config's fields
    resources: tuple[str, ...] = ()  # files of the twin's resources/ the native FMU carries too


def plant_sources() -> list[Path]:
    return [HERE / "plant" / "plant.c"]


def signal_sources() -> list[Path]:
    return [HERE / "signal" / "sampled.c"]


def controller_sources(core: Path = CORE) -> list[Path]:
    """The adapter, the core of ``core`` and sdp_ipm.c.

    The core is mhhinf.c and the files it includes (``#include "x.c"`` or ``"x.h"``, found
    recursively in ``core``, or sdp_ipm.c from fmu_controller/), with mhhinf.h. Other C files in
    the folder (drivers, tests) are not part of the FMU."""
    main = core / "mhhinf.c"
    if not main.exists():
        cores = sorted(core.glob("*.c"))
        if len(cores) != 1:
            raise NativeBuildError(f"no controller core in {core}: mhhinf.c expected")
        main = cores[0]  # a stand-in core of one file (the tests')
    found: list[Path] = []
    todo = [main, CORE / "mhhinf.h" if not (core / "mhhinf.h").exists() else core / "mhhinf.h"]
    while todo:
        path = todo.pop(0)
        if path in found:
            continue
        found.append(path)
        for name in re.findall(r'^\s*#\s*include\s+"([^"]+)"', path.read_text(), re.MULTILINE):
            for where in (core, CORE, SDP_IPM.parent):
                if (where / name).exists():
                    todo.append(where / name)
                    break
            else:
                raise NativeBuildError(f"{path.name} includes {name}, found neither in {core} nor beside it")
    if SDP_IPM not in found:
        found.append(SDP_IPM)
    return [HERE / "controller_fmu.c", *found]


NATIVE: dict[str, NativeSpec] = {
    spec.name: spec
    for spec in (
        NativeSpec("WMRPlantNative", "WMRPlant", "fmus.plant", plant_sources),
        NativeSpec("MHHinfControllerNative", "MHHinfController", "fmus.mhhinf", controller_sources, True),
        NativeSpec("SampledSignalNative", "SampledSignal", "cosim.export.sampled_signal", signal_sources,
                   resources=("samples.csv",)),
    )
}

_CAUSALITY = {"parameter": "FMU_PARAMETER", "calculatedParameter": "FMU_CALCULATED_PARAMETER",
              "input": "FMU_INPUT", "output": "FMU_OUTPUT", "local": "FMU_LOCAL",
              "independent": "FMU_INDEPENDENT"}
_VARIABILITY = {"constant": "FMU_CONSTANT", "fixed": "FMU_FIXED", "tunable": "FMU_TUNABLE",
                "discrete": "FMU_DISCRETE", "continuous": "FMU_CONTINUOUS"}
_TYPES = {"Real": "FMU_REAL", "Integer": "FMU_INTEGER", "Boolean": "FMU_BOOLEAN", "String": "FMU_STRING"}


@dataclass(frozen=True)
class Variable:
    """One ScalarVariable of the twin's model description."""

    name: str
    vr: int
    type: str
    causality: str
    variability: str
    start: str | None


def read_variables(md: ET.Element) -> list[Variable]:
    """The twin's variables in value-reference order (they must be 0, 1, 2, …)."""
    found = []
    for sv in md.iter("ScalarVariable"):
        kind = next(child for child in sv if child.tag in _TYPES)
        found.append(Variable(sv.get("name", ""), int(sv.get("valueReference", "-1")), kind.tag,
                              sv.get("causality", "local"), sv.get("variability", "continuous"),
                              kind.get("start")))
    found.sort(key=lambda v: v.vr)
    if [v.vr for v in found] != list(range(len(found))):
        raise NativeBuildError("the twin's value references are not 0 … n-1")
    for v in found:
        if not re.fullmatch(r"[A-Za-z_]\w*", v.name):
            raise NativeBuildError(f"variable {v.name!r} is not a C identifier")
    return found


def probe_checks(spec: NativeSpec, variables: Sequence[Variable]) -> dict[str, tuple[str, int]]:
    """{name: (C check, minimum)} of every settable Real or Integer, found by setting test values on
    an instance of the twin's Python class (fmus.guard.GuardedSlave refuses a value by setting
    its ``fault``): finite (NaN refused, −1 and 0 taken), non-negative (−1 refused), positive
    (0 refused), or for an Integer the least value taken."""
    cls = getattr(importlib.import_module(spec.module), spec.twin)
    slave = cls(instance_name="probe")
    by_name = {var.name: var for var in slave.vars.values()}

    def refused(name: str, value: float) -> bool:
        slave.fault = None
        by_name[name].setter(value)
        bad = slave.fault is not None
        slave.fault = None
        return bad

    checks: dict[str, tuple[str, int]] = {}
    for v in variables:
        if v.causality not in ("parameter", "input") or v.type not in ("Real", "Integer"):
            continue
        if v.type == "Integer":
            taken = [k for k in range(-10, 1001) if not refused(v.name, k)]
            bounded = v.name in ADAPTER_PARAMETERS and taken  # the adapter checks its own maximum
            if not taken or taken != list(range(taken[0], taken[-1] + 1 if bounded else 1001)):
                raise NativeBuildError(f"{spec.twin}.{v.name}: the integers taken are not a minimum and up")
            checks[v.name] = ("FMU_CHECK_MIN_INT", taken[0]) if taken[0] > -10 else ("FMU_CHECK_NONE", 0)
            continue
        nan, neg, zero = refused(v.name, math.nan), refused(v.name, -1.0), refused(v.name, 0.0)
        inf = refused(v.name, math.inf)
        if not nan and not inf:
            kind = "FMU_CHECK_NONE"
        elif zero:
            kind = "FMU_CHECK_POSITIVE"
        elif neg:
            kind = "FMU_CHECK_NON_NEGATIVE"
        else:
            kind = "FMU_CHECK_FINITE"
        checks[v.name] = (kind, 0)
    return checks


def _c_string(text: str) -> str:
    out = []
    for ch in text.encode("utf-8"):
        if ch in (0x22, 0x5C):
            out.append("\\" + chr(ch))
        elif 0x20 <= ch < 0x7F:
            out.append(chr(ch))
        else:
            out.append(f"\\{ch:03o}")
    return '"' + "".join(out) + '"'


def _c_double(text: str | None) -> str:
    value = float(text) if text not in (None, "") else 0.0
    if not math.isfinite(value):
        raise NativeBuildError(f"start value {text!r} is not finite")
    return repr(value)  # the shortest text that reads back as the same double


def variables_header(name: str, guid: str, twin: str, variables: Sequence[Variable],
                     checks: dict[str, tuple[str, int]]) -> str:
    """The text of fmu_variables.h for the FMU ``name``."""
    lines = [
        f"/* Generated by fmus/native/build.py from {twin}.fmu's modelDescription.xml: do not edit.",
        " * The variables of the native FMU, as its pythonfmu twin has them; the checks probed from",
        " * its Python class. FMU_TIME_TOL is plant_models.timing.TIME_TOL. */",
        "#ifndef FMU_VARIABLES_H",
        "#define FMU_VARIABLES_H",
        "",
        f"#define FMU_MODEL_IDENTIFIER {_c_string(name)}",
        f"#define FMU_GUID {_c_string(guid)}",
        f"#define FMU_TIME_TOL {TIME_TOL!r}",
        "",
        "enum {",
        *(f"    FMU_VR_{v.name} = {v.vr}," for v in variables),
        f"    FMU_N_VARIABLES = {len(variables)}",
        "};",
        "",
        "#define FMU_VARIABLE_TABLE { \\",
    ]
    for v in variables:
        check, minimum = checks.get(v.name, ("FMU_CHECK_NONE", 0))
        start = "0.0" if v.type == "String" else _c_double(v.start)
        if v.type == "Boolean" and v.start is not None:
            start = "1.0" if v.start == "true" else "0.0"
        text = _c_string(v.start or "") if v.type == "String" else "NULL"
        lines.append(f"    {{{_c_string(v.name)}, {v.vr}u, {_TYPES[v.type]}, {_CAUSALITY[v.causality]}, "
                     f"{_VARIABILITY[v.variability]}, {start}, {text}, {check}, {minimum}}}, \\")
    lines += ["}", "", "#endif", ""]
    return "\n".join(lines)


_C_TYPES = {"Real": "double", "Integer": "int", "String": "const char *"}
_MAP_KINDS = {"Real": "FMU_MAP_DOUBLE", "Integer": "FMU_MAP_INT", "String": "FMU_MAP_TEXT"}


def config_fields(header: Path) -> dict[str, tuple[str, int | None]]:
    """The fields of ``typedef struct { … } mh_config;`` in ``header``: {name: (C type, array
    length or None)}."""
    text = re.sub(r"/\*.*?\*/", " ", header.read_text(), flags=re.DOTALL)
    match = re.search(r"typedef\s+struct\s*\{([^}]*)\}\s*mh_config\s*;", text)
    if match is None:
        raise NativeBuildError(f"no typedef struct {{ … }} mh_config; in {header}")
    fields: dict[str, tuple[str, int | None]] = {}
    for declaration in filter(None, (d.strip() for d in match.group(1).split(";"))):
        m = re.fullmatch(r"((?:const\s+)?\w+\s*\**)\s*(.+)", declaration, re.DOTALL)
        if m is None:
            raise NativeBuildError(f"cannot read the mh_config field {declaration!r}")
        base = " ".join(m.group(1).replace("*", " *").split())
        for item in m.group(2).split(","):
            n = re.fullmatch(r"\s*(\**)\s*(\w+)\s*(?:\[(\d+)\])?\s*", item)
            if n is None:
                raise NativeBuildError(f"cannot read the mh_config field {item!r}")
            ctype = (base + (" " + n.group(1) if n.group(1) else "")).replace("* *", "**")
            fields[n.group(2)] = (ctype.strip(), int(n.group(3)) if n.group(3) else None)
    return fields


#: Parameters that the controller FMU's adapter reads itself, not the core (controller_fmu.c):
#: sample_hold, the outputs held between sampling instants (fmus/controller.py).
ADAPTER_PARAMETERS = frozenset({"sample_hold"})


def config_map_header(variables: Sequence[Variable], header: Path) -> tuple[str, list[str]]:
    """fmu_config_map.h: every parameter of the FMU onto the mh_config field of its name (or
    entry j−1 of an array field for a name ending in j, c1 … c5 onto c[5]), checked against the
    field's type; and the names of the parameters with no field.

    A parameter with no field (the twin has it, the core not yet) is mapped as "start value only":
    the FMU keeps the variable, and refuses any other value with fmi2Error, saying why; a field
    of the wrong type is a build error."""
    fields = config_fields(header)
    entries, unmapped = [], []
    for v in variables:
        if v.causality != "parameter":
            continue
        want = _C_TYPES.get(v.type)
        field = fields.get(v.name)
        m = re.fullmatch(r"(\w*?)(\d+)", v.name)
        if field is not None and field[1] is None:
            where = f"offsetof(mh_config, {v.name})"
        elif (m is not None and (array := fields.get(m.group(1))) is not None and array[1] is not None
              and 1 <= int(m.group(2)) <= array[1]):
            field = array
            where = f"offsetof(mh_config, {m.group(1)}) + {int(m.group(2)) - 1} * sizeof({field[0]})"
        elif v.name in ADAPTER_PARAMETERS:
            entries.append(f"    {{FMU_VR_{v.name}, 0, FMU_MAP_ADAPTER}}, \\")
            continue
        else:
            unmapped.append(v.name)
            entries.append(f"    {{FMU_VR_{v.name}, 0, FMU_MAP_START_ONLY}}, \\")
            continue
        if field[0] != want:
            raise NativeBuildError(f"parameter {v.name} ({v.type}) maps onto an mh_config field of type "
                                   f"{field[0]}, expected {want}")
        entries.append(f"    {{FMU_VR_{v.name}, {where}, {_MAP_KINDS[v.type]}}}, \\")
    text = "\n".join([
        "/* Generated by fmus/native/build.py: every parameter of the FMU onto the mh_config field of",
        " * its name (mhhinf.h); FMU_MAP_START_ONLY: no such field, only the start value is taken.",
        " * Do not edit. */",
        "#ifndef FMU_CONFIG_MAP_H",
        "#define FMU_CONFIG_MAP_H",
        "",
        "#include <stddef.h>",
        "",
        "#define FMU_CONFIG_MAP { \\",
        *entries,
        "}",
        "",
        "#endif",
        "",
    ])
    return text, unmapped


def native_description(md_bytes: bytes, name: str, guid: str, sources: Sequence[str]) -> bytes:
    """The twin's model description made the native FMU's."""
    root = ET.fromstring(md_bytes)
    root.set("modelName", name)
    root.set("guid", guid)
    root.set("generationTool", "wmr-mhhinf fmus/native/build.py (C99, no Python inside)")
    root.set("generationDateAndTime", datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))
    root.set("description", (root.get("description", "") + " - native C, needs no Python").strip())
    cs = root.find("CoSimulation")
    if cs is None:
        raise NativeBuildError("the twin has no CoSimulation element")
    for key, value in (("modelIdentifier", name), ("needsExecutionTool", "false"),
                       ("canHandleVariableCommunicationStepSize", "true"), ("canInterpolateInputs", "false"),
                       ("canBeInstantiatedOnlyOncePerProcess", "false"), ("canGetAndSetFMUstate", "true"),
                       ("canSerializeFMUstate", "true"), ("canNotUseMemoryManagementFunctions", "true")):
        cs.set(key, value)
    for old in cs.findall("SourceFiles"):
        cs.remove(old)
    files = ET.Element("SourceFiles")
    for source in sources:
        ET.SubElement(files, "File", name=source)
    cs.insert(0, files)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _run(command: Sequence[str], what: str, cwd: Path | None = None) -> str:
    try:
        done = subprocess.run(list(command), cwd=cwd, capture_output=True, text=True, timeout=600)
    except FileNotFoundError as exc:
        raise NativeBuildError(f"{what}: {command[0]} not found") from exc
    if done.returncode != 0:
        raise NativeBuildError(f"{what} failed ({' '.join(command)}):\n{done.stderr.strip()[-4000:]}")
    return done.stdout + done.stderr


def compiler_available() -> bool:
    """Whether there is a C compiler to build the native FMUs with."""
    return bool(os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc"))


def compiler() -> str:
    """The system C compiler: $CC, else cc."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise NativeBuildError("no C compiler: set CC or install cc")
    return cc


def compile_linux(stage: Path, name: str, c_files: Sequence[str], target: Path, extra: Sequence[str] = (),
                  cc: str | None = None, log: Callable[[str], None] = print) -> Path:
    """Compile the staged sources into ``target`` (<name>.so); check its dependencies and exports."""
    output = _run([cc or compiler(), *CFLAGS, "-fPIC", "-shared", "-fvisibility=hidden", *extra,
                   "-o", str(target), *c_files, "-lm"], f"{name}: compiling", cwd=stage)
    if output.strip():
        log(f"{name}: compiler warnings:\n{output.strip()}")
    needed = set(re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]",
                            _run(["readelf", "-d", str(target)], f"{name}: readelf")))
    if not needed <= ALLOWED_NEEDED:
        raise NativeBuildError(f"{name}.so needs {sorted(needed - ALLOWED_NEEDED)}: libc and libm only")
    symbols = _run(["nm", "-D", "--defined-only", str(target)], f"{name}: nm")
    exported = set(re.findall(r"\sT\s+(\w+)", symbols))
    missing = sorted(set(FMI2_FUNCTIONS) - exported)
    extra_symbols = sorted(s for s in exported - set(FMI2_FUNCTIONS) if not s.startswith("_"))
    if missing or extra_symbols:
        raise NativeBuildError(f"{name}.so exports: missing {missing}, unexpected {extra_symbols}")
    return target


def compile_win64(stage: Path, name: str, c_files: Sequence[str], target: Path,
                  log: Callable[[str], None] = print) -> Path | None:
    """Cross-compile ``target`` (<name>.dll) with mingw-w64 where it is installed; check its
    exports and imports. None where there is no mingw-w64."""
    if shutil.which(MINGW) is None:
        log(f"{name}: no {MINGW}: no win64 binary (apt-get install mingw-w64)")
        return None
    output = _run([MINGW, *CFLAGS, "-shared", "-static-libgcc", "-o", str(target), *c_files, "-lm"],
                  f"{name}: cross-compiling for win64", cwd=stage)
    if output.strip():
        log(f"{name}: win64 compiler warnings:\n{output.strip()}")
    dump = _run([MINGW_OBJDUMP, "-p", str(target)], f"{name}: objdump -p")
    table = dump.split("[Ordinal/Name Pointer] Table", 1)[-1].split("\n\n", 1)[0]
    exported = set(re.findall(r"\]\s+(\w+)", table))
    dlls = {d.lower() for d in re.findall(r"DLL Name: (\S+)", dump)}
    missing = sorted(set(FMI2_FUNCTIONS) - exported)
    unexpected = sorted(exported - set(FMI2_FUNCTIONS) - WIN64_ALSO_EXPORTED)
    if missing or unexpected:
        raise NativeBuildError(f"{name}.dll exports: missing {missing}, unexpected {unexpected}")
    if not dlls <= ALLOWED_DLLS:
        raise NativeBuildError(f"{name}.dll imports {sorted(dlls - ALLOWED_DLLS)}: only the C runtime may be")
    return target


def model_sources(spec: NativeSpec, core: Path | None) -> list[Path]:
    """The model's sources of ``spec``, the controller's with the core of ``core`` if given."""
    if spec.sources is controller_sources and core is not None:
        return controller_sources(core)
    return spec.sources()


_SMOKE = r"""
import ctypes, sys
lib = ctypes.CDLL(sys.argv[1])
S = ctypes.c_char_p
LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, S, ctypes.c_int, S, S)
messages = []
logger = LOGGER(lambda env, name, status, category, message: messages.append(message.decode()))
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", LOGGER), ("allocate", ctypes.c_void_p), ("free", ctypes.c_void_p),
                ("finished", ctypes.c_void_p), ("env", ctypes.c_void_p)]
lib.fmi2Instantiate.restype = ctypes.c_void_p
lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
callbacks = Callbacks(logger, None, None, None, None)
c = lib.fmi2Instantiate(b"build", 1, sys.argv[2].encode(), b"", ctypes.byref(callbacks), 0, 1)
if not c:
    sys.exit("fmi2Instantiate failed: " + "; ".join(messages))
lib.fmi2FreeInstance(ctypes.c_void_p(c))
"""


def smoke_test(so: Path, guid: str) -> None:
    """Instantiate and free the compiled FMU once, in a separate process."""
    done = subprocess.run([sys.executable, "-c", _SMOKE, str(so), guid], capture_output=True, text=True,
                          timeout=120)
    if done.returncode != 0:
        raise NativeBuildError(f"{so.name}: {done.stderr.strip()[-2000:]}")


def stage_sources(spec: NativeSpec, stage: Path, header: str, core: Path | None = None) -> list[str]:
    """Copy the sources of ``spec`` flat into ``stage`` with the generated header; returns the
    .c files to compile (sdp_ipm.c is left out when the core includes it)."""
    shared = sorted(p for p in FMI2.iterdir() if p.suffix in (".c", ".h"))
    model = model_sources(spec, core)
    compiled: list[str] = []
    included = {m.group(1) for p in model if p.suffix == ".c"
                for m in re.finditer(r'#include "(\w+\.c)"', p.read_text())}
    for path in [*shared, *model]:
        target = stage / path.name
        if target.exists():
            raise NativeBuildError(f"two sources named {path.name}: sources/ is flat")
        shutil.copyfile(path, target)
        if path.suffix == ".c" and path.name not in included:
            compiled.append(path.name)
    (stage / "fmu_variables.h").write_text(header)
    return compiled


def source_hash(spec: NativeSpec, twin_md: bytes, core: Path | None = None) -> str:
    digest = hashlib.sha256(twin_md)
    model = model_sources(spec, core)
    for path in [*sorted(FMI2.iterdir()), *model, Path(__file__).resolve()]:
        if path.is_file():
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    digest.update(_run([compiler(), "--version"], "compiler version").encode())
    return digest.hexdigest()[:16]


def build_native(spec: NativeSpec, twin_fmu: Path, out_dir: Path, core: Path | None = None,
                 win64: bool = True, log: Callable[[str], None] = print) -> Path:
    """Build, check and validate one native FMU from its twin's .fmu; returns its path.

    ``core``: the folder of the controller core's sources (default fmus/native/controller;
    the tests pass a stand-in)."""
    from fmpy.validation import validate_fmu

    with zipfile.ZipFile(twin_fmu) as z:
        twin_md = z.read("modelDescription.xml")
        data = {name: z.read(f"resources/{name}") for name in spec.resources}
    md = ET.fromstring(twin_md)
    variables = read_variables(md)
    checks = probe_checks(spec, variables)
    table = "\n".join(f"{v}" for v in variables) + repr(sorted(checks.items()))
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"wmr-mhhinf:{spec.name}:{table}")) + "}"
    header = variables_header(spec.name, guid, spec.twin, variables, checks)
    target = out_dir / f"{spec.name}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"build_{spec.name}_") as tmp:
        stage = Path(tmp) / "sources"
        stage.mkdir()
        compiled = stage_sources(spec, stage, header, core)
        if spec.config_map:
            text, unmapped = config_map_header(variables, stage / "mhhinf.h")
            (stage / "fmu_config_map.h").write_text(text)
            if unmapped:
                log(f"{spec.name}: the core has no field in mh_config for {', '.join(unmapped)}: the FMU "
                    "takes only their start values (any other value is refused with fmi2Error)")
        binaries = {f"binaries/linux64/{spec.name}.so":
                    compile_linux(stage, spec.name, compiled, Path(tmp) / f"{spec.name}.so", log=log)}
        smoke_test(binaries[f"binaries/linux64/{spec.name}.so"], guid)
        dll = compile_win64(stage, spec.name, compiled, Path(tmp) / f"{spec.name}.dll", log=log) if win64 \
            else None
        if dll is not None:
            binaries[f"binaries/win64/{spec.name}.dll"] = dll
        sources = sorted(p.name for p in stage.iterdir())
        description = native_description(twin_md, spec.name, guid, compiled)
        partial = out_dir / f".{spec.name}.fmu.partial"
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", description)
            for arc, path in binaries.items():
                z.write(path, arc)
            for source in sources:
                z.write(stage / source, f"sources/{source}")
            for name, content in data.items():
                z.writestr(f"resources/{name}", content)
        problems = validate_fmu(str(partial))
        if problems:
            partial.unlink()
            raise NativeBuildError(f"{spec.name}: fmpy validation failed: " + "; ".join(problems))
        partial.replace(target)
    return target


def build(names: Sequence[str], twins: dict[str, Path], out_dir: Path, clean: bool = False,
          log: Callable[[str], None] = print) -> list[Path]:
    """Build the native FMUs ``names`` (rebuilding only stale ones unless ``clean``) from the twin
    FMUs ``twins`` ({twin name: .fmu path}); returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in names:
        spec = NATIVE[name]
        twin = twins.get(spec.twin)
        if twin is None or not Path(twin).exists():
            raise NativeBuildError(f"{name}: its twin {spec.twin}.fmu is needed (build it first)")
        with zipfile.ZipFile(twin) as z:
            key = source_hash(spec, z.read("modelDescription.xml"))
        target = out_dir / f"{name}.fmu"
        stamp = out_dir / f".{name}.fmu.key"
        if not clean and target.exists() and stamp.exists() and stamp.read_text() == key:
            log(f"{name}: up to date ({target})")
        else:
            build_native(spec, Path(twin), out_dir, log=log)
            stamp.write_text(key)
            log(f"{name}: built {target} ({target.stat().st_size / 1e3:.0f} kB)")
        paths.append(target)
    return paths
