import math

import pytest

from pcckit.symbolic import ModelError, load_model, shipped_models

GOOD = """name = "two"
[[sections]]
length = 0.1
pitch_radius = 0.01
tendon_angles_deg = [0, 90, 180, 270]
max_bending = 1.0
[[sections]]
length = 0.2
pitch_radius = 0.01
tendon_angles_deg = [45, 165, 285]
max_bending = 2.0
"""


def write(tmp_path, text):
    p = tmp_path / "robot.toml"
    p.write_text(text)
    return p


def test_default_model_is_hku_triple():
    m = load_model()
    assert "hku-triple" in shipped_models()
    assert m.name == "hku-triple" and m.n_sections == 3 and m.n_tendons == 9
    assert [s.length for s in m.sections] == [0.12] * 3
    assert [s.tendon_angles_deg for s in m.sections] == [(0, 120, 240), (40, 160, 280), (80, 200, 320)]
    assert all(math.isclose(s.max_bending, math.pi / 2) for s in m.sections)
    assert load_model("hku-triple") == m


def test_custom_model(tmp_path):
    m = load_model(write(tmp_path, GOOD))
    assert m.n_sections == 2 and m.n_tendons == 7 and math.isclose(m.total_length, 0.3)


@pytest.mark.parametrize(
    "edit, key, expected",
    [
        (lambda t: t.replace("length = 0.1\n", "", 1), "sections[0].length", "missing"),
        (lambda t: t.replace("length = 0.1", 'length = "long"'), "sections[0].length", "positive number"),
        (lambda t: t.replace("length = 0.2", "length = -0.2"), "sections[1].length", "positive number"),
        (lambda t: t.replace("length = 0.1", "length = true"), "sections[0].length", "positive number"),
        (lambda t: t.replace("max_bending = 2.0", "max_bending = 4.0"), "sections[1].max_bending", "(0, pi]"),
        (lambda t: t.replace("pitch_radius = 0.01\n", "pitch_radius = 0.01\ncolour = 3\n", 1), "colour", "unknown key"),
        (lambda t: t + "\nextra = 1\n", "extra", "unknown key"),
        (lambda t: t.replace('name = "two"', "name = 3"), "name", "letters, digits"),
        (lambda t: t.replace("[0, 90, 180, 270]", "[0]"), "tendon_angles_deg", "at least 2"),
        (lambda t: t.replace("[0, 90, 180, 270]", '[0, "a"]'), "tendon_angles_deg[1]", "finite number"),
        (lambda t: 'name = "none"\nsections = []\n', "sections", "at least one section"),
        (lambda t: 'name = "none"\n', "sections", "missing"),
        (lambda t: t.replace("[[sections]]", "[[sections", 1), "invalid TOML", "TOML"),
    ],
)
def test_malformed_model_names_file_and_key(tmp_path, edit, key, expected):
    p = write(tmp_path, edit(GOOD))
    with pytest.raises(ModelError) as exc:
        load_model(p)
    msg = str(exc.value)
    assert str(p) in msg and key in msg and expected in msg


def test_missing_file(tmp_path):
    with pytest.raises(ModelError, match="cannot read"):
        load_model(tmp_path / "nope.toml")
