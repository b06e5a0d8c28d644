"""The doc harness: the commands and code of README.md and docs/*.md, extracted to run.

What runs (``extract``):

* ``bash``/``sh`` fences: every line starting with ``aerotri`` or ``python -m aerotri``
  (continued with ``\\``; ``# comments`` dropped; the ``aerotri`` part of an ``a && b``
  chain, the rest being installation steps); other lines (``printf``, ``mkdir``, ``cp``,
  a ``for ... done`` loop) are shell steps run with bash, in a fence with an aerotri
  command (the set-up of its data); a fence without one is not the harness's.  Braces
  (``area{1..6}``) and globs are expanded as bash would.
* ``console`` fences: ``$ aerotri ...`` lines, with the output that follows them compared
  line by line (trailing blanks ignored; ``...`` matches anything, as in doctest).
* ``python`` fences: run statement by statement in one namespace per document; a
  ``print(...)`` whose comment is a repr (``# Accuracy(m_x=0.151 m, ...)``) must print
  it (``...`` matches anything, as in doctest).
* Untagged and ``text`` fences are synopses and outputs: not run.

Markers, an HTML comment on one of the three lines before a fence:
``<!-- doc-harness: slow -->`` (runs under ``-m slow`` only),
``<!-- doc-harness: skip REASON -->`` (e.g. a Dask cluster that is not here).
A fence that names ``../shared/realdata/...`` data that is absent is skipped.
"""

from __future__ import annotations

import ast
import doctest
import glob
import io
import re
import shlex
from contextlib import redirect_stdout
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
RUN_LANGS = {"bash", "sh", "shell"}
MARK = re.compile(r"<!--\s*doc-harness:\s*(\w+)\s*(.*?)\s*-->")
FENCE = re.compile(r"^( *)```(\w*)[ \t]*\n(.*?)^\1```", re.S | re.M)
REPR_COMMENT = re.compile(r"^[A-Z]\w*\(")


@dataclass
class Step:
    kind: str                 # "aerotri", "shell", "python"
    text: str                 # the command or code as written
    line: int                 # line in the document
    args: list = field(default_factory=list)    # aerotri: the arguments after "aerotri"
    expected: str | None = None                 # console: the output shown


@dataclass
class Fence:
    doc: Path
    line: int
    lang: str
    steps: list
    marks: dict

    @property
    def id(self) -> str:
        return f"{self.doc.name}:{self.line}"

    def missing_data(self, workdir: Path) -> list[str]:
        """The ``../shared`` paths the fence names that are not there."""
        paths = re.findall(r"\.\./shared/[^\s'\"\\]+", "\n".join(s.text for s in self.steps))
        return [p for p in paths if not (workdir / p).exists()]


def _marks(text: str, start: int) -> dict:
    before = text[:start].splitlines()[-3:]
    return {m.group(1): m.group(2) for ln in before for m in MARK.finditer(ln)}


def _logical_lines(body: str, first_line: int):
    """(line number, text) of the fence's lines, ``\\`` continuations joined."""
    out, buf, start = [], "", None
    for k, raw in enumerate(body.splitlines()):
        if start is None:
            start = first_line + k
        if raw.rstrip().endswith("\\"):
            buf += raw.rstrip()[:-1] + " "
            continue
        out.append((start, buf + raw))
        buf, start = "", None
    return out


def _aerotri_args(cmd: str) -> list[str] | None:
    words = shlex.split(cmd, comments=True)
    if words[:1] == ["aerotri"]:
        return words[1:]
    if words[:3] == ["python", "-m", "aerotri"]:
        return words[3:]
    return None


def _shell_steps(body: str, first_line: int) -> list[Step]:
    steps, loop = [], None
    for ln, text in _logical_lines(body, first_line):
        s = text.strip()
        if loop is not None:
            loop.text += "\n" + s
            if s == "done" or s.startswith("done"):
                steps.append(loop)
                loop = None
            continue
        if not s or s.startswith("#"):
            continue
        if s.startswith(("for ", "while ")):
            loop = Step("shell", s, ln)
            continue
        parts = [p.strip() for p in s.split("&&")]
        if len(parts) > 1 and any(_aerotri_args(p) is not None for p in parts):
            # an installation chain: only its aerotri part runs here
            steps += [Step("aerotri", p, ln, _aerotri_args(p)) for p in parts
                      if _aerotri_args(p) is not None]
            continue
        args = _aerotri_args(s)
        steps.append(Step("aerotri", s, ln, args) if args is not None else Step("shell", s, ln))
    return steps


def _console_steps(body: str, first_line: int) -> list[Step]:
    steps = []
    for k, raw in enumerate(body.splitlines()):
        if raw.startswith("$ "):
            cmd = raw[2:]
            steps.append(Step("aerotri", cmd, first_line + k, _aerotri_args(cmd), ""))
        elif steps:
            steps[-1].expected += raw + "\n"
    return steps


def extract(doc: Path) -> list[Fence]:
    """The runnable fences of a document, in order."""
    text = doc.read_text()
    fences = []
    for m in FENCE.finditer(text):
        indent, lang = len(m.group(1)), m.group(2)
        body = "\n".join(ln[indent:] for ln in m.group(3).splitlines())
        line = text[:m.start()].count("\n") + 2         # the first line of the body
        if lang in RUN_LANGS:
            steps = _shell_steps(body, line)
        elif lang == "console":
            steps = _console_steps(body, line)
        elif lang == "python":
            steps = [Step("python", body, line)]
        else:
            continue
        if lang in RUN_LANGS and not any(st.kind == "aerotri" or "aerotri " in st.text
                                         for st in steps):
            continue            # no aerotri command: not the harness's (benchmarks, installs)
        if steps:
            fences.append(Fence(doc, line - 1, lang, steps, _marks(text, m.start())))
    return fences


def expand(args: list[str], cwd: Path) -> list[str]:
    """Bash's brace (``a{1..3}``, ``{x,y}``) and glob expansion of the words."""
    out = []
    for a in args:
        for w in _braces(a):
            hits = sorted(glob.glob(w, root_dir=cwd)) if any(c in w for c in "*?[") else []
            out += hits or [w]
    return out


def _braces(word: str) -> list[str]:
    m = re.search(r"\{([^{}]*)\}", word)
    if not m:
        return [word]
    inner = m.group(1)
    r = re.fullmatch(r"(-?\d+)\.\.(-?\d+)", inner)
    if r:
        a, b = int(r.group(1)), int(r.group(2))
        alts = [str(v) for v in (range(a, b + 1) if a <= b else range(a, b - 1, -1))]
    elif "," in inner:
        alts = inner.split(",")
    else:
        return [word]
    return [x for alt in alts for x in _braces(word[:m.start()] + alt + word[m.end():])]


def output_matches(expected: str, got: str) -> bool:
    """The output of a command against the transcript of a doc (line ends stripped,
    ``...`` matching anything)."""
    want = "\n".join(ln.rstrip() for ln in expected.splitlines()) + "\n"
    have = "\n".join(ln.rstrip() for ln in got.splitlines()) + "\n"
    return doctest.OutputChecker().check_output(want, have, doctest.ELLIPSIS)


def run_python(code: str, namespace: dict, where: str) -> list[str]:
    """Run ``code`` statement by statement; return the mismatches of printed reprs."""
    tree = ast.parse(code)
    lines = code.splitlines()
    checker = doctest.OutputChecker()
    problems = []
    for node in tree.body:
        src = ast.get_source_segment(code, node)
        buf = io.StringIO()
        with redirect_stdout(buf):
            exec(compile(ast.Module([node], []), where, "exec"), namespace)  # noqa: S102
        out = buf.getvalue()
        print(out, end="")
        comment = _comment(lines[node.end_lineno - 1])
        is_print = (isinstance(node, ast.Expr) and isinstance(node.value, ast.Call)
                    and getattr(node.value.func, "id", None) == "print")
        if is_print and comment and REPR_COMMENT.match(comment):
            if not checker.check_output(comment + "\n", out.strip() + "\n",
                                        doctest.ELLIPSIS):
                problems.append(f"{where}: {src.strip()}\n  doc:  {comment}\n  gave: "
                                f"{out.strip()}")
    return problems


def _comment(line: str) -> str | None:
    """The ``# comment`` of a line of Python (outside strings), stripped."""
    import tokenize

    try:
        toks = list(tokenize.generate_tokens(io.StringIO(line + "\n").readline))
    except (tokenize.TokenError, IndentationError):
        return None
    c = [t.string for t in toks if t.type == tokenize.COMMENT]
    return c[-1].lstrip("#").strip() if c else None
