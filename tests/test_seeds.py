import pytest

from swmctl.errors import SwmctlError
from swmctl.utils.seeds import format_seed_spec, parse_seed_spec


def test_ranges_and_lists():
    assert parse_seed_spec("0-3,7,10-11") == [0, 1, 2, 3, 7, 10, 11]
    assert parse_seed_spec(" 5 ") == [5]
    assert parse_seed_spec("3,1-2,2") == [1, 2, 3]
    assert len(parse_seed_spec("0-300")) == 301


@pytest.mark.parametrize("bad", ["", "a", "5-2", "1-", "-3", "1,,2", "1-2-3", "0.5"])
def test_bad_specs_raise_one_line(bad):
    with pytest.raises(SwmctlError) as e:
        parse_seed_spec(bad)
    assert "\n" not in str(e.value)


def test_format_roundtrip():
    seeds = [0, 1, 2, 5, 7, 8]
    assert format_seed_spec(seeds) == "0-2,5,7-8"
    assert parse_seed_spec(format_seed_spec(seeds)) == seeds
