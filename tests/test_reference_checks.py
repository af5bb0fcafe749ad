"""Bad input to the ray-traced reference: its seed, samples, mask and scene (issue 16).

``reference_visibility`` refuses, with one line naming the problem, a seed outside the
jitter hash's 64 bits (``vocab.params.check_seed``), a sample count that is not an integer
in [1, MAX_REFERENCE_SAMPLES], a coverage mask that is not an (H, W) bool array (nothing is
converted: an int mask of 0/2 would otherwise be read as something), and a G-buffer whose
``scene_digest`` is not the scene's; the CLI exits 2 with one line and writes nothing.
"""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import shadowlab as sl
from shadowlab import cli
from shadowlab.vocab.constants import MAX_REFERENCE_SAMPLES
from shadowlab.vocab.errors import ParameterError, ShadowlabError

from test_bad_input import BASE, with_change


@pytest.fixture(scope="module")
def base():
    scene = sl.scene_from_dict(BASE)
    return scene, sl.render_gbuffer(scene)


def other_scene():
    return sl.scene_from_dict(with_change(("light", "position"), [2, 5, 1]))


def with_mask(gb, mask):
    return dataclasses.replace(gb, mask=mask)


CASES = [
    ("seed -1", lambda s, g: sl.reference_visibility(s, g, seed=-1), ["seed", "[0, 18446744073709551615]", "-1"]),
    ("seed 2**64", lambda s, g: sl.reference_visibility(s, g, seed=2**64), ["seed", "18446744073709551616"]),
    ("seed 1.5", lambda s, g: sl.reference_visibility(s, g, seed=1.5), ["seed must be an integer", "1.5"]),
    ("seed a string", lambda s, g: sl.reference_visibility(s, g, seed="3"), ["seed must be an integer", "'3'"]),
    ("samples 0", lambda s, g: sl.reference_visibility(s, g, samples=0), ["samples must be in [1, 65536]", "0"]),
    ("samples above the bound", lambda s, g: sl.reference_visibility(s, g, samples=MAX_REFERENCE_SAMPLES + 1),
     ["samples must be in [1, 65536]", "65537"]),
    ("samples 10**400", lambda s, g: sl.reference_visibility(s, g, samples=10**400), ["samples", "digits"]),
    ("samples 2.5", lambda s, g: sl.reference_visibility(s, g, samples=2.5), ["samples must be an integer", "2.5"]),
    ("samples True", lambda s, g: sl.reference_visibility(s, g, samples=True), ["samples must be an integer", "True"]),
    ("samples nan", lambda s, g: sl.reference_visibility(s, g, samples=float("nan")), ["samples must be an integer"]),
    ("mask of int8", lambda s, g: sl.reference_visibility(s, with_mask(g, g.mask.astype(np.int8) * 2)),
     ["gb.mask must be an (H, W) bool array", "int8"]),
    ("mask a list", lambda s, g: sl.reference_visibility(s, with_mask(g, g.mask.tolist())),
     ["gb.mask must be an (H, W) bool array", "list"]),
    ("mask 3-D", lambda s, g: sl.reference_visibility(s, with_mask(g, g.mask[..., None])),
     ["gb.mask must be an (H, W) bool array", "(24, 32, 1)"]),
    ("G-buffer of another scene", lambda s, g: sl.reference_visibility(other_scene(), g),
     ["G-buffer was rendered from another scene", "reference"]),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_reference_refuses_with_one_line(case, base):
    _, thunk, words = case
    with pytest.raises(ParameterError) as info:
        thunk(*base)
    message = str(info.value)
    assert isinstance(info.value, ShadowlabError) and "\n" not in message, message
    for word in words:
        assert word in message, message


def test_accepted_inputs_still_trace(base):
    """The bounds are inclusive and integral floats/NumPy integers are taken as integers: the
    checks refuse nothing the reference can compute, and change no result."""
    scene, gb = base
    top = sl.reference_visibility(scene, gb, samples=4, seed=2**64 - 1)
    assert top.shape == gb.mask.shape and np.all((0 <= top) & (top <= 1))
    np.testing.assert_array_equal(sl.reference_visibility(scene, gb, samples=np.int64(4), seed=4.0),
                                  sl.reference_visibility(scene, gb, samples=4, seed=4))
    undigested = dataclasses.replace(gb, scene_digest=None)   # a hand-made G-buffer: nothing to compare
    np.testing.assert_array_equal(sl.reference_visibility(scene, undigested), sl.reference_visibility(scene, gb))


CLI_CASES = [
    ("reference --samples above the bound", ["reference", "{scene}", "--samples", "65537", "--out", "{out}"],
     "--samples must be in [1, 65536], got 65537"),
    ("reference --samples 0", ["reference", "{scene}", "--samples", "0", "--out", "{out}"],
     "--samples must be in [1, 65536], got 0"),
    ("compare --samples above the bound", ["compare", "{scene}", "--samples", "100000", "--out", "{out}"],
     "--samples must be in [1, 65536], got 100000"),
    ("reference --seed 2**64", ["reference", "{scene}", "--seed", str(2**64), "--out", "{out}"], "--seed must be in"),
]


@pytest.mark.parametrize("case", CLI_CASES, ids=[c[0] for c in CLI_CASES])
def test_cli_refuses_with_one_line_and_exit_2(case, tmp_path, capsys):
    _, argv, words = case
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(BASE))
    out = tmp_path / "out"
    assert cli.main([a.format(scene=scene, out=out) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("shadowlab: error: "), err
    assert words in err and "Traceback" not in err, err
    assert not out.exists()
