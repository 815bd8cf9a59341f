"""Configured copies of an FMU file: resources replaced, and String parameters given new starts.

An SSP tool that sets no String parameter (OMSimulator's importer takes Real, Integer and
Boolean values only) still runs a component with the String values its scenario needs when the
component's FMU is a copy that starts with them. Both kinds of this project's FMUs read such
starts from their resources (``fmus/guard.py`` :func:`~fmus.guard.configured_start`, and the
native layer ``fmus/native/fmi2/cosim.h``): a String parameter ``name`` starts with the text of
``resources/start_values/<name>.txt``. :func:`configured_copy` writes those files and the
matching ``start`` attributes into ``modelDescription.xml``, so that the description stays
true of the copy; every other entry of the archive is copied unchanged. The copy's GUID is the
FMU's followed by ``-cfg`` and a digest of what was configured: a copy is another FMU (OMSimulator
unpacks one FMU per GUID, so two copies of one GUID would share their resources), and both kinds
of FMU accept such a GUID (the native layer checks the prefix; pythonfmu checks none).
"""

from __future__ import annotations

import hashlib
import os
import re
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping
from pathlib import Path

from cosim.export.sampled_signal import SAMPLES_CSV
from fmus.guard import MAX_START_TEXT, START_VALUES

MODEL_DESCRIPTION = "modelDescription.xml"
#: What a configured copy's GUID adds to its FMU's: this and 16 hex digits of a digest. (Not
#: "+": with a "+" in the GUID libcosimpy 0.0.6 crashed (SIGSEGV) on every run of a pythonfmu
#: copy, with "-" or "_" it did not; why was not found.)
GUID_SUFFIX = "-cfg"
_CONFIGURED = re.compile(rf"{GUID_SUFFIX}[0-9a-f]{{16}}$")
#: The names a configured start may have (its file is named after it).
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: A character XML 1.0 cannot hold (its Char production), which a description's start cannot.
_NOT_XML = re.compile("[^\t\n\r\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")
#: The time stamp of the entries a copy writes (the earliest a zip holds): an export is the
#: same bytes whenever it is made.
_STAMP = (1980, 1, 1, 0, 0, 0)


def string_parameters(description: ET.Element) -> dict[str, ET.Element]:
    """{name: its <String> element} of the String parameters of a parsed modelDescription.xml."""
    found = {}
    for sv in description.iter("ScalarVariable"):
        for child in sv:
            if child.tag == "String" and sv.get("causality") == "parameter":
                found[sv.get("name", "")] = child
    return found


def string_starts(fmu: Path) -> dict[str, str]:
    """{name: start} of the String parameters of an FMU file's model description."""
    with zipfile.ZipFile(fmu) as zf:
        description = ET.fromstring(zf.read(MODEL_DESCRIPTION))
    return {name: element.get("start", "") for name, element in string_parameters(description).items()}


def configured_copy(
    fmu: Path, target: Path, resources: Mapping[str, str | bytes] | None = None,
    starts: Mapping[str, str] | None = None,
) -> Path:
    """A copy ``target`` of the FMU file ``fmu``: each ``resources/<name>`` of ``resources``
    ({name: text or bytes}) written (text as UTF-8) in place of the FMU's own, each String parameter of
    ``starts`` ({name: text}) made to start with its text, and the GUID made its own (see the
    module docstring). Returns ``target``.

    Raises ValueError for a start of a variable that is no String parameter of the FMU, whose
    name is not an identifier, whose text holds a character XML cannot hold (NUL among them)
    or is longer than :data:`~fmus.guard.MAX_START_TEXT` bytes (the FMUs refuse those).
    Nothing is written then; the copy is written beside ``target`` and moved into place
    (``target`` may be ``fmu`` itself).
    """
    files = {f"resources/{name}": data if isinstance(data, bytes) else data.encode("utf-8")
             for name, data in (resources or {}).items()}
    with zipfile.ZipFile(fmu) as src:
        description = ET.fromstring(src.read(MODEL_DESCRIPTION))
        strings = string_parameters(description)
        for name, text in (starts or {}).items():
            if name not in strings or not _NAME.fullmatch(name):
                raise ValueError(f"{fmu}: {name!r} is not a String parameter of the FMU")
            bad = _NOT_XML.search(text)
            if bad is not None:
                raise ValueError(f"{fmu}: the start of {name} holds U+{ord(bad.group()):04X}, which "
                                 "XML 1.0 (the model description) cannot hold")
            data = text.encode("utf-8")
            if len(data) > MAX_START_TEXT:
                raise ValueError(f"{fmu}: the start of {name} is longer than {MAX_START_TEXT} bytes")
            strings[name].set("start", text)
            files[f"resources/{START_VALUES}/{name}.txt"] = data
        digest = hashlib.sha256(description.get("guid", "").encode())  # a copy of a copy: both steps
        for name in sorted(files):
            digest.update(f"{name}\0{len(files[name])}\0".encode() + files[name])
        base = _CONFIGURED.sub("", description.get("guid", ""))  # and one suffix
        description.set("guid", f"{base}{GUID_SUFFIX}{digest.hexdigest()[:16]}")
        files[MODEL_DESCRIPTION] = ET.tostring(description, encoding="UTF-8", xml_declaration=True)
        partial = Path(target).with_name(f".{Path(target).name}.partial-{os.getpid()}")
        try:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as dst:
                for item in src.infolist():
                    if item.filename not in files:
                        dst.writestr(item, src.read(item))
                for name, data in files.items():
                    dst.writestr(zipfile.ZipInfo(name, _STAMP), data, zipfile.ZIP_DEFLATED)
        except BaseException:
            partial.unlink(missing_ok=True)
            raise
    os.replace(partial, target)
    return target


def with_samples(fmu: Path, text: str, target: Path) -> Path:
    """A copy ``target`` of the (sampled signal) FMU file ``fmu`` whose ``resources/samples.csv``
    is ``text``; returns ``target``."""
    return configured_copy(fmu, target, resources={SAMPLES_CSV: text})
