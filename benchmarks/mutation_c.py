"""Mutation testing of the C controller core (fmus/native/controller/mhhinf.c; on demand, too slow
for every CI run).

    python benchmarks/mutation_c.py [--rev HEAD] [--file fmus/native/controller/mhhinf.c ...]
        [--tests "PYTEST ARGS"] [--sample N --seed S] [--out DIR] [--max-time SECONDS]

REV (default HEAD) is exported with ``git archive`` into OUT/src (OUT default a new
/tmp/cmut.*), so that the run sees one commit and nothing of a working tree others edit; the
compiled interior-point method of the Python controller is built there from that commit's
sdp_ipm.c (as benchmarks/mutation.sh does). The mutants of each ``--file`` are one change at one
place inside a function body (comments, string and character literals, preprocessor lines,
top-level initialisers and the sizes of declared arrays are left alone):

* arithmetic: binary ``+`` <-> ``-``, ``*`` <-> ``/`` (between two operands only: not a
  pointer declaration, a dereference or a cast's ``*``), and ``+=`` <-> ``-=``, ``*=`` <-> ``/=``;
* relational: ``<`` <-> ``<=``, ``>`` <-> ``>=``, ``==`` <-> ``!=``; logical ``&&`` <-> ``||``;
* the unary ``!`` removed;
* literals: integer 0 <-> 1, any other integer n -> n + 1; floating 0.0 -> 1.0, any other x ->
  2x (1.0 -> 2.0, 1e-9 -> 2e-09); ``return 0`` <-> ``return 1`` is among these.

Each mutant is written into the copy and first compiled as tests compile it (binding.build's
command: cc -std=c99 -O3 -fPIC -shared -Wall -Wextra -pedantic, the translation unit that
includes the file: mhhinf.c for the core's files and sdp_ipm.c); one that fails or warns (the
project's builds refuse warnings) is "did not compile", and one whose library is byte for byte
the unmutated one's is "same code" (equivalent by construction); neither is tested. Every other
mutant runs ``pytest -x -q -p no:cacheprovider --basetemp OUT/pytest TESTS`` from inside the
copy with PYTHONPATH=the copy, one process, under ``nice -n 19`` if the script is (the machine is
shared), with a timeout of ``--timeout-factor`` (5) times the clean run's time: "killed" (a test
failed or the process crashed), "timeout" (counted as killed), "survived". The tests compile the
core themselves into the fresh basetemp, so no build of an earlier mutant is reused; the file is
restored (and checked byte for byte) after each mutant. Before the mutants the unmutated copy must
pass TESTS (its time sets the timeout), and a canary (the file with a constructor that aborts at
load appended) must be killed, which shows that the tests build and load the copy's file; the
unmutated copy is run again at the end.

The score is killed (with timeouts) / (killed + timeouts + survived). ``--sample N --seed S``
tests a fixed random sample of N mutants (all are listed), ``--max-time`` stops starting mutants
after that many seconds (the rest "not run"), ``--only`` reruns mutants by index (e.g. the
survivors of an earlier run, see OUT/survivors.txt), ``--list`` only prints the mutants. OUT holds
mutants.json and mutants.csv (file, line, column, operator, original -> mutated, the source line,
result, seconds, the end of pytest's output), survivors.txt and one .diff per mutant tested.
"""

from __future__ import annotations

import argparse
import csv
import difflib
import json
import os
import random
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PY = os.environ.get("PYTHON", "/work/venv/bin/python")
DEFAULT_FILE = "fmus/native/controller/mhhinf.c"
#: the fast tests of the core (test_native_fmus.py is slow throughout: it builds the FMUs), the
#: paper's run compared with the Python controller (the default policy, joint), the same run with
#: the least_r and ladder policies (the only tests of mh_solve_least_r and mh_solve_ladder here)
#: and the state round trip; -x stops at the first failure. About 20 s on the unmutated copy.
#: Not here: the slow fault runs (the only ones with a certified infeasible instance, and with
#: sdp_ipm failing, mh_solve's fallback) and the sanitiser builds; pass them with --tests, e.g. to
#: rerun the survivors with --only.
DEFAULT_TESTS = (
    'tests/test_native_core.py -k "not slow or test_paper_run_equal_python or '
    'test_relaxation_policies_equal_python and (least_r or ladder) or test_state_round_trip"'
)
#: translation units: the file compiled as the tests compile it (fmus/native/controller/binding.py)
CORE_UNIT = "fmus/native/controller/mhhinf.c"
CORE_FILES = ("fmus/native/controller/", "fmu_controller/sdp_ipm.c")
IPM_SOURCE = "fmu_controller/sdp_ipm.c"
IPM_EXTENSION = "fmu_controller/_sdp_ipm.abi3.so"
#: appended to the file: aborts when the library is loaded, so the tests must fail
CANARY = "\n__attribute__((constructor)) static void cmut_canary(void) { abort(); }\n"
CFLAGS = ["-std=c99", "-O3", "-fPIC", "-shared", "-Wall", "-Wextra", "-pedantic"]  # binding.build's

# ---- a small C lexer ---------------------------------------------------------------------------

TOKEN = re.compile(
    r"""
    (?P<ws>[ \t\r\f\v]+|\n)
  | (?P<comment>/\*.*?\*/|//[^\n]*)
  | (?P<string>"(?:\\.|[^"\\\n])*")
  | (?P<char>'(?:\\.|[^'\\\n])*')
  | (?P<number>0[xX][0-9a-fA-F]+[uUlL]*|(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?[fFlLuU]*)
  | (?P<ident>[A-Za-z_]\w*)
  | (?P<punct>->|\+\+|--|<<=|>>=|<<|>>|<=|>=|==|!=|&&|\|\||[-+*/%&|^]=|\.\.\.|[][(){};,.<>=!~?:+\-*/%&|^\#])
  | (?P<other>.)
    """,
    re.VERBOSE | re.DOTALL,
)
KEYWORDS = frozenset({
    "auto", "break", "case", "continue", "default", "do", "else", "for", "goto", "if", "return", "sizeof",
    "switch", "while", "_Alignof",
})
TYPE_WORDS = frozenset({
    "void", "char", "short", "int", "long", "float", "double", "signed", "unsigned", "const", "volatile",
    "static", "extern", "register", "inline", "restrict", "_Bool", "_Complex", "struct", "union", "enum",
    "size_t", "ptrdiff_t", "clock_t", "FILE",
})


@dataclass
class Tok:
    kind: str
    text: str
    start: int
    line: int


def lex(text: str) -> list[Tok]:
    """Tokens without whitespace and comments; preprocessor lines (with continuations) dropped."""
    toks: list[Tok] = []
    line = 1
    pos = 0
    while pos < len(text):
        if pos == 0 or text[pos - 1] == "\n":
            m = re.compile(r"[ \t]*#(?:[^\n\\]|\\.)*", re.DOTALL).match(text, pos)
            if m:  # a preprocessor line, with its continuations
                line += m.group(0).count("\n")
                pos = m.end()
                continue
        m = TOKEN.match(text, pos)
        assert m is not None
        kind = m.lastgroup or "other"
        if kind not in ("ws", "comment"):
            toks.append(Tok(kind, m.group(0), pos, line))
        line += m.group(0).count("\n")
        pos = m.end()
    return toks


def typedef_names(text: str) -> set[str]:
    """Names declared with typedef (``} name;`` and ``typedef ... name;``) and ``*_t``."""
    plain = "".join(t.text + " " for t in lex(text))
    names = set(re.findall(r"\}\s*(\w+)\s*;", plain))
    names |= set(re.findall(r"\btypedef\b[^;{}]*?\b(\w+)\s*;", plain))
    names |= set(re.findall(r"\b(\w+_t)\b", plain))
    return names


def included_texts(path: Path, dirs: list[Path], seen: set[Path] | None = None) -> list[str]:
    """The file's text and those of its ``#include "..."`` files, found in its folder or dirs."""
    seen = set() if seen is None else seen
    if path in seen or not path.is_file():
        return []
    seen.add(path)
    text = path.read_text()
    out = [text]
    for name in re.findall(r'^\s*#\s*include\s+"([^"]+)"', text, re.MULTILINE):
        for d in [path.parent, *dirs]:
            if (d / name).is_file():
                out += included_texts((d / name).resolve(), dirs, seen)
                break
    return out


# ---- the mutants ----------------------------------------------------------------------------------


@dataclass
class Mutant:
    index: int
    file: str
    line: int
    column: int
    offset: int
    operator: str
    original: str
    mutated: str
    source_line: str
    result: str = "not run"
    seconds: float = 0.0
    detail: str = ""

    @property
    def name(self) -> str:
        return f"{self.file}:{self.line}:{self.column} {self.operator} {self.original} -> {self.mutated}"

    def apply(self, text: str) -> str:
        assert text[self.offset:self.offset + len(self.original)] == self.original
        return text[:self.offset] + self.mutated + text[self.offset + len(self.original):]


SWAP = {
    "+": ("arith", "-"), "-": ("arith", "+"), "*": ("arith", "/"), "/": ("arith", "*"),
    "+=": ("arith-assign", "-="), "-=": ("arith-assign", "+="),
    "*=": ("arith-assign", "/="), "/=": ("arith-assign", "*="),
    "<": ("relational", "<="), "<=": ("relational", "<"), ">": ("relational", ">="),
    ">=": ("relational", ">"), "==": ("relational", "!="), "!=": ("relational", "=="),
    "&&": ("logical", "||"), "||": ("logical", "&&"),
}


def mutate_number(text: str) -> str | None:
    m = re.fullmatch(r"((?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?)([fFlLuU]*)", text)
    if m is None:  # hexadecimal: left alone
        return None
    body, suffix = m.groups()
    if re.fullmatch(r"\d+", body):
        n = int(body)
        new = {0: 1, 1: 0}.get(n, n + 1)
        return str(new) + suffix
    x = float(body)
    new = "1.0" if x == 0.0 else repr(2.0 * x)
    if not re.search(r"[.eE]", new):
        new += ".0"
    return new + suffix


def mutants_of(rel: str, text: str, types: set[str], first_index: int = 0) -> list[Mutant]:
    """Every mutant of the file's function bodies, in source order."""
    toks = lex(text)
    types = types | TYPE_WORDS
    lines = text.splitlines()
    out: list[Mutant] = []

    # brackets: the partner of each ( [ { and whether a { opens a function body
    partner: dict[int, int] = {}
    stack: list[int] = []
    for i, t in enumerate(toks):
        if t.text in "([{" and t.kind == "punct":
            stack.append(i)
        elif t.text in ")]}" and t.kind == "punct":
            j = stack.pop()
            partner[i], partner[j] = j, i
    in_body = [False] * len(toks)
    depth = 0
    body_depth = None
    for i, t in enumerate(toks):
        if t.kind == "punct" and t.text == "{":
            if depth == 0 and i > 0 and toks[i - 1].text == ")":
                body_depth = 0
            depth += 1
        elif t.kind == "punct" and t.text == "}":
            depth -= 1
            if body_depth is not None and depth == body_depth:
                body_depth = None
        elif body_depth is not None:
            in_body[i] = True

    def is_type(t: Tok) -> bool:
        return t.kind == "ident" and t.text in types

    def is_cast_close(i: int) -> bool:
        """toks[i] is the ')' of a cast like (double), (mh_controller *)."""
        j = partner.get(i)
        if j is None or j == i - 1:
            return False
        if j > 0 and (toks[j - 1].text == "sizeof" or toks[j - 1].kind == "ident"
                      or toks[j - 1].text in (")", "]")):
            return False  # sizeof (type), a call, (a)(b)
        inner = toks[j + 1:i]
        return bool(inner) and is_type(inner[0]) and all(is_type(t) or t.text == "*" for t in inner)

    def operand_end(i: int) -> bool:
        """toks[i] ends an operand (so that a following + - * / is binary)."""
        t = toks[i]
        if t.kind == "number" or t.kind in ("string", "char"):
            return True
        if t.kind == "ident":
            return t.text not in KEYWORDS and t.text not in types
        if t.text == ")":
            j = partner.get(i, 0)
            if j > 0 and toks[j - 1].text in ("if", "while", "for", "switch"):
                return False  # if (...) *p = ...
            return not is_cast_close(i)
        return t.text in ("]", "++", "--")

    # declarator brackets (the size of a declared array) are left alone
    skip = [False] * len(toks)
    decl = False  # the current statement starts with a type
    binary_star = [False] * len(toks)
    stmt_depth = 0
    pdepth = 0
    init_brace = [False] * len(toks)  # a { } of an initialiser (= {0.0, 0.0}), not a block
    braces: list[bool] = []
    for i, t in enumerate(toks):
        if t.text == "{":
            init_brace[i] = i > 0 and (toks[i - 1].text == "=" or (
                toks[i - 1].text in (",", "{") and bool(braces) and braces[-1]))
            braces.append(init_brace[i])
        elif t.text == "}" and braces:
            init_brace[i] = braces.pop()
    for i, t in enumerate(toks):
        if t.text in ("(", "["):
            pdepth += 1
        elif t.text in (")", "]"):
            pdepth -= 1
        if t.text == "*" and i > 0 and operand_end(i - 1):
            binary_star[i] = True
        starts = i == 0 or toks[i - 1].text == ";" or (
            toks[i - 1].text in ("{", "}") and not init_brace[i - 1]) or (
            toks[i - 1].text == "(" and i > 1 and toks[i - 2].text == "for")
        if starts:
            decl = is_type(t)
            stmt_depth = pdepth
        if t.text == "[" and decl and i >= 2 and toks[i - 1].kind == "ident":
            before = toks[i - 2]
            if is_type(before) or (before.text == "*" and not binary_star[i - 2]) or (
                    before.text == "," and pdepth - 1 == stmt_depth):
                for k in range(i, partner[i] + 1):
                    skip[k] = True
                k = partner[i] + 1
                while k < len(toks) and toks[k].text == "[":  # double a[5][10]
                    for m in range(k, partner[k] + 1):
                        skip[m] = True
                    k = partner[k] + 1

    def add(t: Tok, op: str, new: str, original: str | None = None) -> None:
        col = t.start - (text.rfind("\n", 0, t.start) + 1) + 1
        out.append(Mutant(first_index + len(out), rel, t.line, col, t.start, op, original or t.text, new,
                          lines[t.line - 1].strip()))

    for i, t in enumerate(toks):
        if not in_body[i] or skip[i]:
            continue
        if t.kind == "number":
            new = mutate_number(t.text)
            if new is not None:
                add(t, "literal", new)
        elif t.kind == "punct" and t.text in SWAP:
            op, new = SWAP[t.text]
            if t.text in ("+", "-", "*", "/") and not (i > 0 and operand_end(i - 1)):
                continue  # unary, a dereference or a pointer declarator
            add(t, op, new)
        elif t.kind == "punct" and t.text == "!":
            add(t, "not-removed", "")
    return out


# ---- running -------------------------------------------------------------------------------------


def sh(cmd: list[str], cwd: Path, timeout: float | None = None,
       env: dict | None = None) -> tuple[int, str, float]:
    """rc (-999 for a timeout), output, seconds; the process group is killed on a timeout."""
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        rc = -999
    return rc, out, time.monotonic() - t0


class Copy:
    def __init__(self, src: Path, out: Path, tests: list[str]):
        self.src = src
        self.out = out
        self.tests = tests
        self.env = dict(os.environ, PYTHONPATH=str(src), PYTHONDONTWRITEBYTECODE="1")
        self.cc = os.environ.get("CC", "cc")

    def unit_of(self, rel: str) -> tuple[str, list[str]]:
        """The translation unit compiled for rel, and the include flags."""
        if rel.startswith(CORE_FILES):
            return CORE_UNIT, ["-I", str(self.src / "fmu_controller")]
        d = self.src / rel
        incs = [str(d.parent), str(self.src / "fmu_controller"), str(self.src / "fmus/native/fmi2"),
                str(self.src / "fmus/native/controller")]
        return rel, [x for i in incs for x in ("-I", i)]

    def compile(self, rel: str) -> tuple[bool, str, bytes]:
        """Compile rel's unit as the tests do: ok (no error, no warning), output, the library."""
        unit, incs = self.unit_of(rel)
        with tempfile.TemporaryDirectory(dir=self.out) as tmp:
            lib = Path(tmp) / "lib.so"
            rc, msg, _ = sh([self.cc, *CFLAGS, *incs, str(self.src / unit), "-o", str(lib), "-lm"], self.src)
            ok = rc == 0 and not msg.strip()
            return ok, msg, lib.read_bytes() if ok else b""

    def build_ipm(self) -> None:
        rc, msg, _ = sh(["gcc", "-O3", "-std=c99", "-g0", "-shared", "-fPIC", "-o", IPM_EXTENSION,
                         IPM_SOURCE, "-lm"], self.src)
        if rc != 0:
            raise SystemExit(f"building {IPM_EXTENSION} failed:\n{msg}")

    def pytest(self, timeout: float | None) -> tuple[int, str, float]:
        cmd = [PY, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "--basetemp",
               str(self.out / "pytest"), *self.tests]
        return sh(cmd, self.src, timeout, self.env)


def tail(text: str, n: int = 12) -> str:
    lines = [x for x in text.splitlines() if x.strip()]
    return "\n".join(lines[-n:])


def write_log(out: Path, mutants: list[Mutant], meta: dict) -> None:
    (out / "mutants.json").write_text(json.dumps({"meta": meta, "mutants": [asdict(m) for m in mutants]},
                                                 indent=1))
    with (out / "mutants.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["index", "file", "line", "column", "operator", "original", "mutated", "result", "seconds",
                    "source_line"])
        for m in mutants:
            w.writerow([m.index, m.file, m.line, m.column, m.operator, m.original, m.mutated, m.result,
                        f"{m.seconds:.1f}", m.source_line])


def counts(mutants: list[Mutant]) -> dict[str, int]:
    c: dict[str, int] = {}
    for m in mutants:
        c[m.result] = c.get(m.result, 0) + 1
    return c


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rev", default="HEAD")
    ap.add_argument("--file", action="append", help=f"C file to mutate, repeatable (default {DEFAULT_FILE})")
    ap.add_argument("--tests", default=DEFAULT_TESTS, help=f"pytest arguments (default: {DEFAULT_TESTS})")
    ap.add_argument("--sample", type=int, default=0, help="test a random sample of N mutants (0: all)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default="", help="comma-separated mutant indexes to test (after --sample)")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default a new /tmp/cmut.*)")
    ap.add_argument("--max-time", type=float, default=0.0,
                    help="stop starting mutants after this many seconds (0: no limit)")
    ap.add_argument("--timeout-factor", type=float, default=5.0)
    ap.add_argument("--list", action="store_true", help="print the mutants and stop")
    args = ap.parse_args(argv)
    files = args.file or [DEFAULT_FILE]
    tests = shlex.split(args.tests)
    out = (args.out or Path(tempfile.mkdtemp(prefix="cmut.", dir="/tmp"))).resolve()
    out.mkdir(parents=True, exist_ok=True)
    src = out / "src"
    if src.exists():
        raise SystemExit(f"{src} exists: give a new --out")
    src.mkdir()
    t_start = time.monotonic()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.rev], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", args.rev], check=True, capture_output=True,
                            text=True).stdout.strip()
    copy = Copy(src, out, tests)
    originals = {rel: (src / rel).read_text() for rel in files}

    mutants: list[Mutant] = []
    for rel in files:
        inc_dirs = [src / "fmu_controller", src / "fmus/native/controller", src / "fmus/native/fmi2"]
        types: set[str] = set()
        for t in included_texts((src / rel).resolve(), inc_dirs):
            types |= typedef_names(t)
        mutants += mutants_of(rel, originals[rel], types, len(mutants))
    print(f"mutation run of {args.rev} ({commit[:10]}) in {out}: {', '.join(files)}, {len(mutants)} mutants")
    if args.list:
        for m in mutants:
            print(f"{m.index:4d} {m.name}    | {m.source_line}")
        return 0

    chosen = list(mutants)
    if args.sample and args.sample < len(chosen):
        chosen = sorted(random.Random(args.seed).sample(chosen, args.sample), key=lambda m: m.index)
    if args.only:
        wanted = {int(x) for x in args.only.split(",") if x.strip()}
        chosen = [m for m in chosen if m.index in wanted]
    meta = {"rev": args.rev, "commit": commit, "files": files, "tests": tests, "sample": args.sample,
            "seed": args.seed, "generated": len(mutants), "chosen": len(chosen), "src": str(src)}

    copy.build_ipm()
    baseline: dict[str, bytes] = {}
    for rel in files:
        ok, msg, lib = copy.compile(rel)
        if not ok:
            raise SystemExit(f"the unmutated {rel} does not compile warning-free:\n{msg}")
        _, _, lib2 = copy.compile(rel)
        baseline[rel] = lib if lib == lib2 else b""  # "same code" only where the build is reproducible
    rc, text, clean = copy.pytest(None)
    print(f"clean run: rc {rc}, {clean:.1f} s\n{tail(text, 3)}")
    if rc != 0:
        raise SystemExit("the unmutated copy fails the tests: no mutation run")
    timeout = max(30.0, args.timeout_factor * clean)
    meta.update(clean_seconds=round(clean, 1), timeout=round(timeout, 1))
    for rel in files:  # the canary: a mutant the tests must kill
        path = src / rel
        path.write_text(originals[rel] + CANARY)
        try:
            ok, msg, _ = copy.compile(rel)
            rc, text, secs = copy.pytest(timeout) if ok else (0, msg, 0.0)
        finally:
            path.write_text(originals[rel])
        print(f"canary of {rel}: {'compiled' if ok else 'did not compile'}, rc {rc}, {secs:.1f} s")
        if not ok or rc == 0:
            raise SystemExit(f"the canary of {rel} was not killed: the tests do not build the copy's file\n"
                             + tail(text))

    diffs = out / "diffs"
    diffs.mkdir(exist_ok=True)
    for n, m in enumerate(chosen, 1):
        if args.max_time and time.monotonic() - t_start > args.max_time:
            print(f"--max-time reached: {len(chosen) - n + 1} mutants not run")
            break
        path = src / m.file
        mutated = m.apply(originals[m.file])
        (diffs / f"{m.index:04d}.diff").write_text("".join(difflib.unified_diff(
            originals[m.file].splitlines(True), mutated.splitlines(True), m.file, m.file + " (mutant)", n=2)))
        t0 = time.monotonic()
        path.write_text(mutated)
        try:
            ok, msg, lib = copy.compile(m.file)
            if not ok:
                m.result, m.detail = "did not compile", tail(msg, 4)
            elif baseline[m.file] and lib == baseline[m.file]:
                m.result = "same code"
            else:
                if m.file == IPM_SOURCE:
                    copy.build_ipm()
                rc, text, _ = copy.pytest(timeout)
                if rc == -999:
                    m.result = "timeout"
                elif rc == 0:
                    m.result = "survived"
                elif rc in (4, 5):
                    m.result = "error"  # pytest's usage error / no tests: not the mutant's doing
                else:
                    m.result = "killed"
                m.detail = tail(text)
        finally:
            path.write_text(originals[m.file])
            if m.file == IPM_SOURCE:
                copy.build_ipm()
        assert path.read_text() == originals[m.file]
        m.seconds = time.monotonic() - t0
        print(f"[{n}/{len(chosen)}] {m.index:4d} {m.result:15s} {m.seconds:5.1f} s  {m.name}", flush=True)
        write_log(out, mutants, meta)

    rc, text, secs = copy.pytest(None)
    print(f"clean run again: rc {rc}, {secs:.1f} s")
    meta.update(clean_again_rc=rc, seconds=round(time.monotonic() - t_start, 1))
    write_log(out, mutants, meta)
    tested = [m for m in chosen if m.result != "not run"]
    c = counts(tested)
    killed, timeouts, survived = c.get("killed", 0), c.get("timeout", 0), c.get("survived", 0)
    survivors = [m for m in tested if m.result == "survived"]
    (out / "survivors.txt").write_text(
        "".join(f"{m.index} {m.name}    | {m.source_line}\n" for m in survivors))
    print(f"generated {len(mutants)}, chosen {len(chosen)}, run {len(tested)}: {c}")
    score = (killed + timeouts) / max(killed + timeouts + survived, 1)
    print(f"score: ({killed} killed + {timeouts} timeout) / ({killed + timeouts + survived} with "
          f"{survived} survived) = {100 * score:.1f} %  (same code {c.get('same code', 0)}, "
          f"did not compile {c.get('did not compile', 0)}, not run {len(chosen) - len(tested)})")
    print(f"ran {time.monotonic() - t_start:.0f} s; survivors: {out / 'survivors.txt'}")
    for m in survivors:
        print(f"  {m.index:4d} {m.name}    | {m.source_line}")
    if rc != 0:
        print("the unmutated copy failed at the end: the results are not to be trusted")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
