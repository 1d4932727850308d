"""docs/tutorial.md runs as written: its ```python blocks, in order, in one namespace.

A ```text block right after a python block is that block's expected output (compared line by
line, trailing spaces ignored). Shell blocks are ```sh and are not run. The tutorial checks refdem
against hand-computed equations with ``assert``; the planted-bug tests show those checks fail when
one formula of refdem is wrong, in the block that checks that formula.
"""
from __future__ import annotations

import contextlib
import io
import re
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import refdem.geometry.sphere_sphere
import refdem.integrator
import refdem.laws.hertz_mindlin
import refdem.physics
import refdem.scene
from planted_source import planted_copy, run_python

TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorial.md"
FENCE = re.compile(r"^```(\S*)[ \t]*$")
LANGUAGES = {"python", "text", "sh"}


@dataclass
class Block:
    number: int  # 1-based among the python blocks
    line: int  # line of the first code line in the markdown file (1-based)
    source: str
    expected: str | None  # the ```text block that follows, if any


def fenced_blocks(text: str) -> list[tuple[str, int, str]]:
    """(language, first code line, code) of every fenced block, in order; unclosed fences are errors."""
    blocks, lang, start, body = [], None, 0, []
    for i, line in enumerate(text.splitlines(), start=1):
        m = FENCE.match(line)
        if lang is None:
            if m:
                lang, start, body = m.group(1), i + 1, []
        elif line.rstrip() == "```":
            blocks.append((lang, start, "\n".join(body) + "\n"))
            lang = None
        else:
            body.append(line)
    if lang is not None:
        raise ValueError(f"code block opened at line {start - 1} is never closed")
    return blocks


def python_blocks(text: str) -> list[Block]:
    fenced = fenced_blocks(text)
    out = []
    for k, (lang, line, code) in enumerate(fenced):
        if lang not in LANGUAGES:
            raise ValueError(f"line {line - 1}: code block language {lang!r} (allowed: {sorted(LANGUAGES)})")
        if lang == "python":
            follows = fenced[k + 1] if k + 1 < len(fenced) else None
            expected = follows[2] if follows and follows[0] == "text" else None
            out.append(Block(len(out) + 1, line, code, expected))
    return out


class BlockFailed(Exception):
    """A python block of the tutorial raised (or printed other than its ```text block)."""

    def __init__(self, path: Path, block: Block, error: BaseException):
        where = failing_line(path, error)
        super().__init__(
            f"{path.name} python block {block.number} (line {block.line}): {type(error).__name__}: {error}"
            + (f"\n  at {path.name}:{where[0]}: {where[1]}" if where else "")
        )
        self.block, self.error = block, error


def failing_line(path: Path, error: BaseException) -> tuple[int, str] | None:
    """(line number, source line) of the innermost traceback frame inside the markdown file."""
    frames = [f for f in traceback.extract_tb(error.__traceback__) if f.filename == str(path)]
    if not frames:
        return None
    lineno = frames[-1].lineno
    return lineno, path.read_text().splitlines()[lineno - 1].strip()


def run_tutorial(path: Path = TUTORIAL, *, check_output: bool = True) -> dict:
    """Execute every python block of ``path`` in order; raise BlockFailed for the first that fails.

    With ``check_output`` a block's printed output must equal the ```text block that follows it.
    """
    namespace: dict = {"__name__": "tutorial"}
    for block in python_blocks(path.read_text()):
        # padding with newlines makes tracebacks point at the markdown line
        code = compile("\n" * (block.line - 1) + block.source, str(path), "exec")
        out = io.StringIO()
        try:
            with contextlib.redirect_stdout(out):
                exec(code, namespace)
        except Exception as exc:  # noqa: BLE001 - any failure of a block is a failure of the tutorial
            raise BlockFailed(path, block, exc) from exc
        if check_output and block.expected is not None:
            got = [s.rstrip() for s in out.getvalue().rstrip("\n").splitlines()]
            want = [s.rstrip() for s in block.expected.rstrip("\n").splitlines()]
            if got != want:
                raise BlockFailed(path, block, AssertionError("printed\n" + "\n".join(got) + "\nexpected\n" + "\n".join(want)))
    return namespace


def test_tutorial_runs_as_written():
    try:
        namespace = run_tutorial()
    except BlockFailed as exc:
        pytest.fail(str(exc))
    assert namespace["scene"].step == 1001


def test_tutorial_covers_the_contact_and_the_results_file():
    """The tutorial still shows the API it teaches (a guard against silently dropping a part)."""
    sources = "\n".join(b.source for b in python_blocks(TUTORIAL.read_text()))
    for needed in (
        "refdem.Scene.from_arrays(", "refdem.MaterialTable(", "refdem.build_pipeline(scene",
        'scene.contacts["sphere_sphere"]', "refdem.Simulation(scene, engines)", "sim.step()",
        "scene.energy", "load_case(", "resolve(case)", "run_resolved(", "read_results(",
    ):
        assert needed in sources, needed


def test_fenced_block_parser():
    text = "a\n```python\nx = 1\n```\n```text\n1\n```\n```sh\nls\n```\n```python\ny = 2\n```\n"
    blocks = python_blocks(text)
    assert [(b.number, b.line, b.source, b.expected) for b in blocks] == [
        (1, 3, "x = 1\n", "1\n"),
        (2, 12, "y = 2\n", None),
    ]
    with pytest.raises(ValueError, match="language 'py'"):
        python_blocks("```py\nx\n```\n")
    with pytest.raises(ValueError, match="never closed"):
        python_blocks("```python\nx = 1\n")


def test_a_failing_block_names_its_number(tmp_path):
    md = tmp_path / "t.md"
    md.write_text("```python\nx = 1\n```\n\n```python\nassert x == 2, 'x is 1'\n```\n")
    with pytest.raises(BlockFailed, match=r"python block 2 \(line 6\): AssertionError: x is 1\n  at t.md:6: assert x == 2"):
        run_tutorial(md)
    md.write_text("```python\nprint(1)\n```\n```text\n2\n```\n")
    with pytest.raises(BlockFailed, match=r"python block 1 \(line 2\): AssertionError: printed"):
        run_tutorial(md)


# -- planted bugs: each wrong formula is caught by the block that checks it --------------------


def _no_ratcheting(v1, v2, w1, w2, r1, r2, un, n):
    """Relative velocity without the anti-ratcheting factor (alpha = 1)."""
    return (v2 - v1) + np.cross(w2, -r2[:, None] * n) - np.cross(w1, r1[:, None] * n)


def _arithmetic_mean(a, b):
    return 0.5 * (a + b)


def _inertia_half(radius, density):
    """1/2 m R^2 instead of 2/5 m R^2."""
    m, inertia = ORIGINAL_SPHERE_MASS_INERTIA(radius, density)
    return m, 1.25 * inertia


def _rotation_backwards(ori, angvel, dt):
    """Orientation turned the wrong way (a sign error in the integrator)."""
    return ORIGINAL_ADVANCE_ORIENTATIONS(ori, -np.asarray(angvel), dt)


def _reduced_mass_wrong(m1, m2, d1, d2):
    """The larger mass instead of m1 m2 / (m1 + m2) (a wrong reduced-mass rule)."""
    return np.maximum(m1, m2)


ORIGINAL_SPHERE_MASS_INERTIA = refdem.scene.sphere_mass_inertia
ORIGINAL_ADVANCE_ORIENTATIONS = refdem.integrator.advance_orientations

PLANTED = {
    # bug name: (module, attribute, replacement, a string of the block that must fail)
    "no anti-ratcheting": (refdem.geometry.sphere_sphere, "incident_velocity_ratcheting", _no_ratcheting,
                           'h["shear_force"], Fs'),
    "kn arithmetic mean": (refdem.physics, "harmonic_mean2", _arithmetic_mean, 'h["kn"], kn'),
    "inertia 1/2 m R^2": (refdem.scene, "sphere_mass_inertia", _inertia_half, "b.inertia, [[I1]"),
    "rotation backwards": (refdem.integrator, "advance_orientations", _rotation_backwards,
                           "rotation_quaternion(w1_new)"),
    "Hertz reduced mass": (refdem.laws.hertz_mindlin, "reduced_mass", _reduced_mass_wrong,
                           'hh["normal_force"], Fn_total'),
}


@pytest.mark.parametrize("bug", sorted(PLANTED))
def test_tutorial_catches_planted_bug(bug, monkeypatch):
    module, attribute, replacement, failing_block = PLANTED[bug]
    monkeypatch.setenv("REFDEM_KERNELS", "numpy")  # the bug is planted in the NumPy reference functors
    monkeypatch.setattr(module, attribute, replacement)
    with pytest.raises(BlockFailed) as info:
        run_tutorial(check_output=False)  # the hand checks, not the printed digits, must catch it
    assert isinstance(info.value.error, AssertionError)
    assert failing_block in info.value.block.source, info.value


#: runs the tutorial against a planted copy of the packages; prints the block that failed, if any
_TUTORIAL_IN_COPY = """
import sys
sys.path.append({tests!r})
from test_tutorial import BlockFailed, run_tutorial
try:
    run_tutorial(__import__("pathlib").Path({tutorial!r}), check_output=False)
except BlockFailed as exc:
    print("FAILED", type(exc.error).__name__)
    print(exc.block.source)
else:
    print("PASSED")
"""


def test_tutorial_catches_a_bug_in_the_compiled_pass_only(tmp_path):
    """The NumPy functors stay right, so every hand check passes; only the last block, which
    compares the compiled pass with them bit for bit, can see the bug (tests/planted_source.py)."""
    copy = planted_copy("compiled_shear_rotation_flipped", tmp_path / "copy")
    out = run_python(copy, _TUTORIAL_IN_COPY.format(tests=str(Path(__file__).resolve().parent),
                                                    tutorial=str(TUTORIAL)))
    assert out.returncode == 0, out.stderr[-3000:]
    verdict, source = out.stdout.split("\n", 1)
    assert verdict == "FAILED AssertionError", out.stdout[-3000:]
    assert "np.array_equal(ref_history, fast_history)" in source
