import pytest

from heapflow.errors import HeapflowError
from heapflow.units import parse_quantity


@pytest.mark.parametrize(
    "text,kind,expected",
    [
        ("11 cm^2/s", "flux", 11e-4),
        ("35 cm**2/s", "flux", 35e-4),
        ("0.69 m", "length", 0.69),
        ("12 mm", "length", 0.012),
        ("1e-4 s", "time", 1e-4),
        ("27.9 deg", "angle", 27.9),
        ("0.5 rad", "angle", 28.64788975654116),
        ("2500 kg/m^3", "density", 2500.0),
        ("2.5 g/cm^3", "density", 2500.0),
        (0.028, "diffusivity", 0.028),
        ("3", "length", 3.0),
    ],
)
def test_parse_quantity_converts_to_heapflow_units(text, kind, expected):
    assert parse_quantity(text, kind) == pytest.approx(expected, rel=1e-12)


def test_wrong_dimension_names_the_key():
    with pytest.raises(HeapflowError, match=r"feed\.q1: .* is not a flux"):
        parse_quantity("3 m", "flux", key="feed.q1")


def test_unknown_unit_names_the_key():
    with pytest.raises(HeapflowError, match=r"geometry\.width: cannot parse"):
        parse_quantity("3 furlongz", "length", key="geometry.width")


def test_bool_is_rejected():
    with pytest.raises(HeapflowError):
        parse_quantity(True, "length")


def test_parse_option_names_the_option_on_one_line():
    from heapflow.units import parse_option

    assert parse_option(None, "length", "--width") is None
    assert parse_option("5mm", "length", "--bin-width") == pytest.approx(5e-3)
    assert parse_option("0.7 mm / px", "scale", "--scale") == pytest.approx(7e-4)
    for bad, kind in (("3 m", "time"), ("3 furlongz", "length"), ("-1mm/px", "scale")):
        with pytest.raises(HeapflowError, match=r"^--opt: ") as exc:
            parse_option(bad, kind, "--opt")
        assert "\n" not in str(exc.value)
