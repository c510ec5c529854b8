import math
import re

import pytest

from pcckit.model import ModelError, load_model, shipped_models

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


def test_mechanics_table(tmp_path):
    """[mechanics]: defaults, a count per section or one for all, derived moduli; a model file with
    the table has statics C generated, so the table joins its content hash."""
    plain = load_model(write(tmp_path, GOOD))
    mech = plain.mechanics
    assert mech.disks_per_section == (10, 10) and mech.gravity == (0.0, 0.0, -9.81) and mech.tip_mass == 0.0
    text = GOOD + ('[mechanics]\nyoungs_modulus = 70e9\npoisson_ratio = 0.25\nbackbone_radius = 0.0005\n'
                   'disks_per_section = [4, 7]\ndisk_mass = 0.002\nbackbone_density = 6450\ntip_mass = 0.02\n'
                   'gravity = [0, -9.81, 0]\n')
    m = load_model(write(tmp_path, text)).mechanics
    assert m.disks_per_section == (4, 7) and m.gravity == (0.0, -9.81, 0.0) and m.backbone_density == 6450
    assert math.isclose(m.shear_modulus, 70e9 / 2.5) and math.isclose(m.second_moment, math.pi * 0.0005 ** 4 / 4)
    assert math.isclose(m.area, math.pi * 0.0005 ** 2)
    with_table = load_model(write(tmp_path, text))
    assert with_table.has_mechanics and not plain.has_mechanics
    assert with_table.content_sha256 != plain.content_sha256
    assert load_model(write(tmp_path, text + "\n# a comment\n")).content_sha256 == with_table.content_sha256
    rao = load_model("rao2021-two-section")
    assert rao.n_sections == 2 and rao.mechanics.disks_per_section == (10, 10) and rao.mechanics.gravity == (0, 0, 0)
    assert [s.tendon_angles_deg for s in rao.sections] == [(90, -30, 210)] * 2


@pytest.mark.parametrize("table, message", [
    ("colour = 1", "unknown key 'colour'"),
    ("youngs_modulus = -1.0", "youngs_modulus: expected a positive number"),
    ("youngs_modulus = 'steel'", "youngs_modulus: expected a positive number"),
    ("poisson_ratio = 0.5", "poisson_ratio: expected a number in [0, 0.5)"),
    ("disks_per_section = [10]", "disks_per_section: expected an integer in [1, 1000] or a list of 2"),
    ("disks_per_section = 0", "disks_per_section"),
    ("disks_per_section = true", "disks_per_section"),
    ("tip_mass = -0.1", "tip_mass: expected a number >= 0"),
    ("gravity = [0, 0]", "gravity: expected 3 numbers"),
    ("gravity = [0, 0, nan]", "gravity[2]"),
    ("backbone_radius = 0.01", "is not inside the tendons of sections[0]"),
])
def test_bad_mechanics_table(tmp_path, table, message):
    with pytest.raises(ModelError, match=re.escape(message)):
        load_model(write(tmp_path, GOOD + "[mechanics]\n" + table + "\n"))
