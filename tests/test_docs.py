"""Every code block of the README, docs/*.md and the shipped model's README, as written
(Sybil parses the Markdown; a document's blocks run in order in one namespace, as a reader
pastes them).

- ``python`` blocks are executed, in a scratch directory that has the repository's
  ``models/``, ``docs/`` and ``mlccst_env/`` (so relative paths work and nothing is written
  into the checkout). A block that needs an optional extra says so in a directive before it,
  ``<!-- skip: next if(missing("torchrl"), reason="the torchrl extra") -->``, and is skipped
  only when that extra is not installed.
- ``bash`` blocks are checked, not run (they train for minutes or start clusters): every
  ``mlccst`` / ``python -m mlccst_env`` / ``python train.py`` line is parsed by the command
  line parser itself (unknown options and bad values fail as they would for a user), a model
  or scenario path it reads must exist (or be written by an earlier command of the same
  document), ``make`` targets must exist in the Makefile, ``pip install`` extras in
  pyproject.toml; any other command must be one of :data:`KNOWN_TOOLS`.
- ``toml`` blocks must parse.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shlex
from pathlib import Path

import pytest
import tomllib

sybil = pytest.importorskip("sybil")  # the dev extra
from sybil import Sybil  # noqa: E402
from sybil.parsers.markdown import CodeBlockParser, PythonCodeBlockParser, SkipParser  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md"),
               *(ROOT / "models").glob("*/README.md")])
#: commands a bash block may use besides mlccst / python / make / pip (not run, not checked)
KNOWN_TOOLS = {"tensorboard", "ray", "cd", "export", "cat", "ls", "nohup", "seq", "git",
               "python3", "benchmarl", "uv", "source", ".", "echo", "python"}
_PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
_EXTRAS = set(_PYPROJECT["project"]["optional-dependencies"])
_MAKE_TARGETS = set(re.findall(r"^([A-Za-z][\w-]*):", (ROOT / "Makefile").read_text(), re.M))


def missing(module: str) -> bool:
    """True when an optional module is not installed (for skip directives)."""
    return importlib.util.find_spec(module) is None


def _expand(line: str) -> str:
    """``$(seq -s, A B)`` -> ``A,...,B`` (the only substitution the docs use)."""
    def seq(m):
        lo, hi = int(m.group(1)), int(m.group(2))
        return ",".join(str(i) for i in range(lo, hi + 1))
    return re.sub(r"\$\(seq -s, (\d+) (\d+)\)", seq, line)


def _commands(text: str) -> list[str]:
    """Logical command lines of a shell block: continuations joined, comments dropped,
    ``&&`` chains split."""
    out, cur = [], ""
    for raw in text.splitlines():
        line = raw.split(" #")[0].rstrip() if not raw.lstrip().startswith("#") else ""
        if line.endswith("\\"):
            cur += line[:-1] + " "
            continue
        cur += line
        if cur.strip():
            out.extend(part.strip() for part in cur.split("&&") if part.strip())
        cur = ""
    return out


def _check_cli(argv: list[str], made: set[str]) -> None:
    from mlccst_env.cli import build_parser

    if argv and argv[0] == "eval":
        model = argv[1] if len(argv) > 1 else ""
        assert model in made or Path(model).exists() or any(
            model.startswith(m) for m in made), f"eval of {model!r}, which nothing wrote"
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        raise AssertionError(f"`mlccst {' '.join(argv)}` is refused by the parser") from exc
    scenario = getattr(args, "scenario", None)
    if scenario and scenario.endswith(".toml"):
        assert Path(scenario).exists(), f"scenario file {scenario} does not exist"
    out = getattr(args, "out", None)
    if out:
        made.add(out)


def check_shell(example) -> None:
    os.chdir(example.namespace["__root__"])
    made = example.namespace.setdefault("__made__", set())
    for cmd in _commands(example.parsed):
        words = shlex.split(_expand(cmd))
        while words and "=" in words[0] and not words[0].startswith("-"):
            words = words[1:]  # VAR=value prefixes
        if not words:
            continue
        tool = words[0].rsplit("/bin/", 1)[-1]  # a venv's tool is the tool
        words[0] = tool
        if tool in ("mlccst",):
            _check_cli(words[1:], made)
        elif tool in ("python", "python3") and words[1:3] == ["-m", "mlccst_env"]:
            _check_cli(words[3:], made)
        elif tool == "python" and len(words) > 1 and words[1] == "train.py":
            rest = words[2:]
            if "--eval" in rest:
                k = rest.index("--eval")
                rest = ["eval", rest[k + 1], *rest[:k], *rest[k + 2:]]
            else:
                rest = ["train", *rest]
            _check_cli(rest, made)
        elif tool == "python" and len(words) > 1 and words[1].endswith(".py"):
            assert (ROOT / words[1]).is_file(), f"script {words[1]} does not exist"
        elif tool == "python" and words[1:3] == ["-m", "venv"]:
            continue
        elif tool == "make":
            for target in (w for w in words[1:] if "=" not in w and not w.startswith("-")):
                assert target in _MAKE_TARGETS, f"make target {target!r} is not in the Makefile"
        elif tool == "pip" or words[:3] == ["python", "-m", "pip"]:
            for w in words:
                m = re.match(r"-?e?\.\[([\w,-]+)\]$", w) or re.match(r"\.\[([\w,-]+)\]$", w)
                if m:
                    unknown = set(m.group(1).split(",")) - _EXTRAS
                    assert not unknown, f"pip extras {sorted(unknown)} are not in pyproject"
        else:
            assert tool in KNOWN_TOOLS, f"unknown command {tool!r} in a shell block: {cmd}"


def check_toml(example) -> None:
    tomllib.loads(example.parsed)


SYBIL = Sybil(parsers=[PythonCodeBlockParser(), SkipParser(),
                       CodeBlockParser(language="bash", evaluator=check_shell),
                       CodeBlockParser(language="toml", evaluator=check_toml)])


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_code_blocks_run_as_written(doc, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    for name in ("models", "docs", "mlccst_env", "benchmarks", "train.py", "Makefile",
                 "pyproject.toml"):
        (tmp_path / name).symlink_to(ROOT / name)
    monkeypatch.chdir(tmp_path)
    document = SYBIL.parse(doc)
    document.namespace.update(missing=missing, __root__=tmp_path)
    examples = list(document)
    assert examples or doc.name != "README.md"
    for example in examples:
        os.chdir(tmp_path)
        try:
            example.evaluate()
        except Exception as exc:  # name the block that failed
            raise AssertionError(f"{doc.relative_to(ROOT)} line {example.line}: {exc}") from exc
