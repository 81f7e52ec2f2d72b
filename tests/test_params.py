import pytest

from tensegrity_gym.params import PRESETS, Params, get_preset


def test_presets_match_thesis_tables():
    rows = {  # rod length, rod mass, stiffness, pretension, max cable speed
        "table_4_1": (1.0, 1.1, 515, 22, 0.02),
        "table_4_2": (0.60, 0.6, 800, 30, 0.10),
        "table_4_3": (0.60, 0.5, 400, 50, 0.20),
        "table_5_1": (0.60, 0.3, 800, 30, 0.10),
    }
    for name, row in rows.items():
        p = get_preset(name)
        assert (p.rod_length, p.rod_mass, p.stiffness, p.pretension, p.max_cable_speed) == row


def test_center_payload_total_mass_is_thesis_value():
    p = PRESETS["center_payload"]
    assert 6 * p.rod_mass + p.payload_mass == pytest.approx(1.5)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("rod_length", -1.0, "rod_length must be a finite number > 0"),
        ("stiffness", float("nan"), "stiffness must be a finite number > 0"),
        ("pretension", -5.0, "pretension must be a finite number >= 0"),
        ("pretension", 500.0, "allowed pretension: 0 to"),
        ("rest_length_range", (0.9, 0.5), "rest_length_range"),
        ("rod_radius", 0.2, "rod_radius must be <"),
    ],
)
def test_impossible_values_raise(field, value, match):
    with pytest.raises(ValueError, match=match):
        Params(**{field: value})


def test_replace_rejects_unknown_fields():
    with pytest.raises(ValueError, match="unknown parameter"):
        Params().replace(stifness=3)
    assert Params().replace(stiffness=600).stiffness == 600


def test_unknown_preset():
    with pytest.raises(ValueError, match="preset must be one of"):
        get_preset("table_9_9")
