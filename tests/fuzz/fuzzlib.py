"""What the fuzz tests share: input mutations, a time bound per case, and the checks every input kind makes.

Each fuzz module defines, per input kind, Hypothesis strategies of inputs (random data, and mutations of a
valid file) and ``check_*`` functions: one case in, an ``AssertionError`` out if the case shows a defect
(a traceback-worthy exception, a hang past the bound, an input file changed, an unclear error, a CLI exit
other than 2). The tests are ``@given(strategy)`` around the checks; ``benchmarks/fuzz.py`` runs the same
pairs (each module's ``FUZZ`` list) for many more cases and counts failures instead of stopping at one.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import io
import json
import os
import re
import signal
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from hypothesis import strategies as st

#: seconds one case may take before it counts as a hang (AUTOINSERT_FUZZ_CASE_S overrides)
CASE_BOUND_S = float(os.environ.get("AUTOINSERT_FUZZ_CASE_S", "10"))
#: the longest error message that still reads as one clear sentence (some list the names they know)
MAX_MESSAGE = 2000


@dataclass(frozen=True)
class Fuzz:
    """One fuzzed entry point: its input kind (the benchmark's row), a name, the strategy and the check."""

    kind: str
    name: str
    strategy: Callable[[], st.SearchStrategy[Any]]
    check: Callable[[Any], None]


# --------------------------------------------------------------------------------------------- time bound
class CaseTimeout(AssertionError):
    """A case ran past :data:`CASE_BOUND_S`: a hang."""


@contextlib.contextmanager
def bounded(seconds: float = CASE_BOUND_S, what: str = "the case") -> Iterator[None]:
    """Fail the case (``CaseTimeout``) if the block runs longer than ``seconds`` (SIGALRM; main thread only).

    The alarm is recorded as well as raised, so code under test that swallows the exception still fails."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        yield
        return
    fired: list[bool] = []

    def on_alarm(signum: int, frame: Any) -> None:
        fired.append(True)
        raise CaseTimeout(f"{what} ran longer than {seconds:g} s (a hang)")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    if fired:
        raise CaseTimeout(f"{what} ran longer than {seconds:g} s (a hang)")


# --------------------------------------------------------------------------------------------- files
@contextlib.contextmanager
def input_file(data: bytes, name: str) -> Iterator[Path]:
    """``data`` written to a fresh temporary folder as ``name``; the folder goes afterwards."""
    with tempfile.TemporaryDirectory(prefix="autoinsert-fuzz-") as d:
        p = Path(d) / name
        p.write_bytes(data)
        yield p


def snapshot(folder: Path, ignore: tuple[str, ...] = ()) -> dict[str, bytes]:
    """The files of ``folder`` (not its sub-folders) by name, those ending in ``ignore`` left out."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())
            if p.is_file() and not (ignore and p.name.endswith(ignore))}


@contextlib.contextmanager
def unchanged(path: Path, ignore: tuple[str, ...] = ()) -> Iterator[None]:
    """Fail if the file at ``path`` (or anything beside it in its folder) differs after the block; names ending
    in ``ignore`` do not count."""
    before = snapshot(path.parent, ignore)
    yield
    after = snapshot(path.parent, ignore)
    assert after.get(path.name) == before.get(path.name), f"the input file {path.name} was modified"
    extra = sorted(set(after) - set(before))
    assert not extra, f"files appeared beside the input: {extra}"
    changed = sorted(k for k in before if after.get(k) != before[k])
    assert not changed, f"files beside the input were modified or removed: {changed}"


# --------------------------------------------------------------------------------------------- messages
def assert_sentence(exc: BaseException, *, names: str | None = None, echo: str = "") -> None:
    """The error reads as one clear sentence: non-empty, one line, not huge (beyond quoting ``echo``, the
    argument the user typed, twice); ``names`` must appear in it."""
    msg = str(exc)
    assert msg.strip(), f"{type(exc).__name__} with an empty message"
    assert "\n" not in msg.strip(), f"{type(exc).__name__} message spans lines: {msg[:300]!r}"
    limit = MAX_MESSAGE + 2 * len(repr(echo))
    assert len(msg) <= limit, f"{type(exc).__name__} message of {len(msg)} characters: {msg[:200]!r}..."
    assert "Traceback" not in msg
    if names is not None:
        assert names in msg, f"{type(exc).__name__} message does not name {names!r}: {msg!r}"


@contextlib.contextmanager
def documented(*expected: type[BaseException], names: str | None = None,
               echo: str = "") -> Iterator[list[BaseException]]:
    """Run the block; an exception must be one of ``expected`` with a clear message (the list holds it)."""
    caught: list[BaseException] = []
    try:
        yield caught
    except CaseTimeout:
        raise
    except expected as exc:
        assert_sentence(exc, names=names, echo=echo)
        caught.append(exc)


# --------------------------------------------------------------------------------------------- the CLI
_ERROR_LINE = re.compile(r"^autoinsert(?: [\w+.-]+)*: error: \S")


def run_cli(argv: Sequence[str], seconds: float = CASE_BOUND_S) -> tuple[int, str, str]:
    """``autoinsert.cli.main(argv)`` in process: (exit code, stdout, stderr); a raised exception propagates."""
    from autoinsert.cli import main

    out, err = io.StringIO(), io.StringIO()
    with bounded(seconds, f"autoinsert {' '.join(argv)[:200]}"), contextlib.redirect_stdout(out), \
            contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:  # argparse's own errors
            code = exc.code if isinstance(exc.code, int) else 2
    return int(code or 0), out.getvalue(), err.getvalue()


def assert_cli_error(argv: Sequence[str], *, allowed: tuple[int, ...] = (), echo: str = "") -> tuple[int, str, str]:
    """The CLI refuses ``argv`` with exit 2 and one line ``autoinsert...: error: ...`` (argparse's usage lines
    aside), no traceback; an exit code in ``allowed`` is accepted too (a valid input). ``echo``: an argument
    the error line may quote."""
    code, out, err = run_cli(argv)
    assert "Traceback" not in err, err[-2000:]
    if code in allowed:  # a valid input: stderr has at most the program's own notes, one line each
        odd = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("autoinsert")]
        assert not odd, f"exit {code} with more than autoinsert's notes on stderr: {err[-1000:]!r}"
        return code, out, err
    assert code == 2, f"exit code {code} (expected 2); stderr: {err[-500:]!r}"
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [i for i, ln in enumerate(lines) if _ERROR_LINE.match(ln)]
    assert len(errors) == 1, f"expected one 'autoinsert: error:' line, got: {err[-1000:]!r}"
    k = errors[0]
    assert k == len(lines) - 1, f"more on stderr after the error line: {err[-1000:]!r}"
    # before it, only argparse's usage: a 'usage:' line and its indented continuations
    before = lines[:k]
    assert not before or (before[0].startswith("usage:") and all(ln.startswith(" ") for ln in before[1:])), \
        f"more on stderr than the error: {err[-1000:]!r}"
    assert len(lines[k]) <= MAX_MESSAGE + 40 + 2 * len(repr(echo)), f"an error line of {len(lines[k])} characters"
    return code, out, err


# --------------------------------------------------------------------------------------------- mutations
#: texts that break number parsers (not numbers, non-finite, huge, odd spellings)
WEIRD_NUMBERS = (
    "nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e309", "-1e309", "1e-400", "0", "-0", "1e308", "-1e308",
    "9" * 400, "1" + "0" * 5000, "0x10", "1_000", " 1 ", "", " ", "abc", "1,5", "\u0663\u0662", "1e", "--1", "+",
    ".", "1.2.3", "True", "null", "'1'", "\x00", "\u00e9", "1e5000", "-0.0e-0", "0b101", "١", "Ⅻ",
)
#: byte strings worth splicing into any file
WEIRD_BYTES = (b"\x00", b"\xff\xfe", b"\xef\xbb\xbf", b"\r", b"\n", b"\r\n", b'"', b"'", b",", b"\\", b"{", b"}", b"[",
               b"]", b"<", b">", b"&", b"\x80", b"\xc3", b"\xed\xa0\x80", b"%", b"*", b"&a", b"!!", b"\t", b"\x1f\x8b")


@st.composite
def mutated_bytes(draw: st.DrawFn, seed: bytes, max_ops: int = 4) -> bytes:
    """``seed`` after 1..max_ops byte edits: truncate, flip a bit, set, insert, delete or duplicate a span."""
    b = bytearray(seed)
    for _ in range(draw(st.integers(1, max_ops))):
        n = len(b)
        op = draw(st.sampled_from(("truncate", "flip", "set", "insert", "delete", "duplicate")))
        if op == "truncate":
            del b[draw(st.integers(0, n)):]
        elif op == "insert":
            i = draw(st.integers(0, n))
            b[i:i] = draw(st.sampled_from(WEIRD_BYTES) | st.binary(min_size=1, max_size=16))
        elif n == 0:
            continue
        elif op == "flip":
            i = draw(st.integers(0, n - 1))
            b[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            b[draw(st.integers(0, n - 1))] = draw(st.integers(0, 255))
        else:
            i = draw(st.integers(0, n - 1))
            j = draw(st.integers(i + 1, min(n, i + 256)))
            if op == "delete":
                del b[i:j]
            else:
                b[j:j] = b[i:j]
    return bytes(b)


_NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?![\w.])")
_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


@st.composite
def mutated_text(draw: st.DrawFn, seed: str, max_ops: int = 3) -> bytes:
    """``seed`` after 1..max_ops token or line edits (a number made weird, words swapped, lines dropped,
    doubled or swapped, the text cut), encoded as UTF-8."""
    text = seed
    for _ in range(draw(st.integers(1, max_ops))):
        op = draw(st.sampled_from(("number", "number", "word", "drop_line", "dup_line", "swap_lines", "cut",
                                   "crlf")))
        lines = text.splitlines(keepends=True)
        if op in ("number", "word"):
            spans = [m.span() for m in (_NUMBER if op == "number" else _WORD).finditer(text)]
            if not spans:
                continue
            i, j = draw(st.sampled_from(spans))
            if op == "number":
                new = draw(st.sampled_from(WEIRD_NUMBERS) | st.floats().map(repr) | st.integers().map(str))
            else:
                words = sorted({text[a:b] for a, b in spans})
                new = draw(st.sampled_from(words) | st.text(max_size=8))
            text = text[:i] + new + text[j:]
        elif op == "cut":
            text = text[:draw(st.integers(0, len(text)))]
        elif op == "crlf":
            text = text.replace("\n", "\r\n")
        elif lines:
            k = draw(st.integers(0, len(lines) - 1))
            if op == "drop_line":
                del lines[k]
            elif op == "dup_line":
                lines.insert(k, lines[k])
            else:
                m = draw(st.integers(0, len(lines) - 1))
                lines[k], lines[m] = lines[m], lines[k]
            text = "".join(lines)
    return text.encode("utf-8", "surrogatepass")


@st.composite
def mutated_csv(draw: st.DrawFn, seed: str, max_ops: int = 3) -> bytes:
    """A CSV ``seed`` with columns dropped, doubled, renamed or swapped, rows dropped or doubled, cells made
    weird (NaN, inf, huge, not numbers, empty), fields added or removed."""
    rows = [list(r) for r in csv.reader(io.StringIO(seed))]
    for _ in range(draw(st.integers(1, max_ops))):
        width = max((len(r) for r in rows), default=0)
        op = draw(st.sampled_from(("drop_col", "dup_col", "rename", "swap_cols", "drop_row", "dup_row", "cell",
                                   "cell", "cell", "extra_field", "missing_field", "blank_header")))
        if not rows or width == 0:
            rows = [[""]]
            continue
        c = draw(st.integers(0, width - 1))
        r = draw(st.integers(0, len(rows) - 1))
        if op == "drop_col":
            rows = [row[:c] + row[c + 1:] for row in rows]
        elif op == "dup_col":
            rows = [row[:c + 1] + row[c:c + 1] + row[c + 1:] for row in rows]
        elif op == "rename" and c < len(rows[0]):
            rows[0][c] = draw(st.sampled_from(sorted(set(rows[0]))) | st.sampled_from(("", " x ", "X", "set",
                                                                                        "source", "q7")))
        elif op == "swap_cols":
            d = draw(st.integers(0, width - 1))
            for row in rows:
                if c < len(row) and d < len(row):
                    row[c], row[d] = row[d], row[c]
        elif op == "drop_row":
            del rows[r]
        elif op == "dup_row":
            rows.insert(r, list(rows[r]))
        elif op == "cell" and c < len(rows[r]):
            rows[r][c] = draw(st.sampled_from(WEIRD_NUMBERS) | st.floats().map(repr) | st.text(max_size=6))
        elif op == "extra_field":
            rows[r].append(draw(st.sampled_from(WEIRD_NUMBERS)))
        elif op == "missing_field" and rows[r]:
            rows[r].pop()
        elif op == "blank_header":
            rows[0] = []
    buf = io.StringIO()
    csv.writer(buf).writerows(rows)
    return buf.getvalue().encode("utf-8", "surrogatepass")


#: values to put where a file has any value: wrong types, non-finite, huge, empty, nested
HUGE_INT = "@@HUGE_INT@@"
DEEP = "@@DEEP@@"
WEIRD_VALUES: tuple[Any, ...] = (
    None, True, False, 0, -1, 1, 2, 7, 1.5, -1e308, 1e308, 1e-320, float("nan"), float("inf"), float("-inf"),
    10 ** 30, 2 ** 63, HUGE_INT, "", "x", "1", "nan", "plate", [], {}, [1, 2, 3], [[1.0] * 6] * 6, [None] * 6,
    {"a": 1}, {"format": None}, DEEP, [0.0] * 7, ["1", "2", "3"],
)


def _paths(obj: Any, prefix: tuple = ()) -> Iterator[tuple]:
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _get(obj: Any, path: tuple) -> Any:
    for k in path:
        obj = obj[k]
    return obj


@st.composite
def mutated_tree(draw: st.DrawFn, seed: Any, max_ops: int = 3) -> Any:
    """A parsed JSON/YAML document ``seed`` with values replaced by :data:`WEIRD_VALUES`, keys deleted or added,
    list items dropped or doubled, containers swapped for the other kind."""
    doc = json.loads(json.dumps(seed))
    for _ in range(draw(st.integers(1, max_ops))):
        paths = list(_paths(doc))
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(("replace", "replace", "replace", "delete", "add", "dup", "retype")))
        if not path:
            if op == "replace":
                doc = copy.deepcopy(draw(st.sampled_from(WEIRD_VALUES)))
            continue
        parent, key = _get(doc, path[:-1]), path[-1]
        # (copies: a later edit must not change the pool's own lists, or generation would not repeat)
        if op == "replace":
            parent[key] = copy.deepcopy(draw(st.sampled_from(WEIRD_VALUES) | st.floats() | st.integers()
                                             | st.text(max_size=8)))
        elif op == "delete":
            del parent[key]
        elif op == "add" and isinstance(parent, dict):
            # keys of other types too: YAML keeps them (JSON writes them as text)
            key = draw(st.sampled_from(("extra", "format", "version", "id", "value", "", 1, 0, None, True, 2.5))
                       | st.text(max_size=6))
            parent[key] = copy.deepcopy(draw(st.sampled_from(WEIRD_VALUES)))
        elif op == "dup" and isinstance(parent, list):
            parent.insert(key, json.loads(json.dumps(parent[key])))
        elif op == "retype":
            v = parent[key]
            parent[key] = list(v.values()) if isinstance(v, dict) else dict(enumerate(v)) if isinstance(v, list) \
                else [v]
    return doc


def _placeholders(text: str, depth: int) -> str:
    for q in ('"', "'", ""):
        text = text.replace(f"{q}{HUGE_INT}{q}", "1" + "0" * 5000).replace(f"{q}{DEEP}{q}", "[" * depth + "]" * depth)
    return text


def dump_json(doc: Any) -> bytes:
    """JSON text of a (mutated) document, NaN and Infinity as Python writes them, placeholders expanded."""
    return _placeholders(json.dumps(doc, allow_nan=True), 100_000).encode()


def dump_yaml(doc: Any) -> bytes:
    """YAML text of a (mutated) document, placeholders expanded."""
    import yaml

    # JSON keys are strings; the int keys of dict(enumerate(...)) came back as strings too
    # 700 levels are past the recursion limit of PyYAML's composer, and quick to parse
    return _placeholders(yaml.safe_dump(doc, sort_keys=False, allow_unicode=True), 700).encode()


#: YAML that safe loaders have to survive
WEIRD_YAML = (
    b"a: &a [1, 2]\nb: [*a, *a, *a]\n",  # aliases
    b"a: &a ['lol','lol','lol','lol','lol','lol','lol','lol','lol']\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\n"
    b"c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\nd: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]\ne: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]\n"
    b"f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]\ng: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]\nh: [*g,*g,*g,*g,*g,*g,*g,*g,*g]\n",
    b"!!python/object/apply:os.system ['true']\n", b"? [a, b]\n: 1\n", b"---\n...\n---\n", b"- - - - -\n",
    b"a: !!binary aGVsbG8=\n", b"a: 2001-12-14t21:59:43.10-05:00\n", b"a: 0o17\nb: 0x1F\nc: 1e3\nd: .inf\ne: .nan\n",
    b"[" * 700 + b"]" * 700, b"{a: " * 600 + b"1" + b"}" * 600, b"\t- x\n", b"a: b: c\n", b"%YAML 9.9\n---\na\n",
    b"1: one\n2: two\nroll_deg: 1\n", b"1: one\nzz: two\n", b"null\n", b"[]\n", b"'x'\n", b"~: 1\n",
)
#: JSON that strict readers have to survive
WEIRD_JSON = (
    b"", b"null", b"[]", b"{}", b'"x"', b"1", b"NaN", b"[" * 100000 + b"]" * 100000,
    b'{"a":' * 50000 + b"1" + b"}" * 50000,
    b"1" + b"0" * 5000, b'{"format": 1e999}', b"\xef\xbb\xbf{}", b'{"a": 1, "a": 2}', b"{'a': 1}", b"\x00",
    b"\xff\xfe{\x00}\x00", b'"\\ud800"',
)
