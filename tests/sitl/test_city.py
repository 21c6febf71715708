"""Random city (seed 2.1.4): deterministic per seed, honours street and building widths."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.city import CitySpec, generate_city


def test_same_seed_same_city_and_different_seed_different_heights() -> None:
    spec = CitySpec(blocks_north=4, blocks_east=6, seed=7)
    assert generate_city(spec) == generate_city(spec)
    other = generate_city(CitySpec(blocks_north=4, blocks_east=6, seed=8))
    assert [b.height_m for b in other] != [b.height_m for b in generate_city(spec)]


@settings(max_examples=50, deadline=None)
@given(
    st.floats(2.0, 60.0), st.floats(2.0, 80.0), st.integers(1, 6), st.integers(1, 6),
    st.floats(-500.0, 500.0), st.floats(-500.0, 500.0), st.integers(0, 2**31),
)
def test_buildings_have_building_width_and_streets_between_them(
    street: float, width: float, nb: int, eb: int, on: float, oe: float, seed: int
) -> None:
    spec = CitySpec(street_width_m=street, building_width_m=width, blocks_north=nb,
                    blocks_east=eb, origin_north_m=on, origin_east_m=oe, seed=seed)
    city = generate_city(spec)
    assert len(city) == nb * eb
    grid = np.array([[b.north_m, b.east_m] for b in city]).reshape(nb, eb, 2)
    for b in city:
        assert b.length_m == pytest.approx(width) and b.width_m == pytest.approx(width)
        assert b.base_m == 0.0 and b.height_m >= spec.min_height_m
    # Gap between facing walls of neighbours is exactly one street.
    if nb > 1:
        assert np.diff(grid[:, :, 0], axis=0) - width == pytest.approx(street)
    if eb > 1:
        assert np.diff(grid[:, :, 1], axis=1) - width == pytest.approx(street)
    assert grid[0, 0, 0] - width / 2 == pytest.approx(on)
    assert grid[0, 0, 1] - width / 2 == pytest.approx(oe)


def test_height_statistics_match_mean_and_std() -> None:
    spec = CitySpec(mean_height_m=40.0, height_std_m=8.0, blocks_north=40, blocks_east=40, seed=3)
    h = np.array([b.height_m for b in generate_city(spec)])
    # 1600 draws: the mean is within 4 standard errors, the spread within 10%.
    assert abs(h.mean() - 40.0) < 4 * 8.0 / 40.0
    assert h.std() == pytest.approx(8.0, rel=0.1)


def test_heights_are_redrawn_not_clipped_at_the_minimum() -> None:
    spec = CitySpec(mean_height_m=5.0, height_std_m=5.0, min_height_m=3.0, blocks_north=20,
                    blocks_east=20, seed=1)
    h = np.array([b.height_m for b in generate_city(spec)])
    assert h.min() >= 3.0
    assert np.sum(h == 3.0) == 0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"street_width_m": 0.0}, "street_width_m"), ({"building_width_m": -1.0}, "building_width_m"),
     ({"height_std_m": -1.0}, "height_std_m"), ({"blocks_east": -1}, "blocks_east")],
)
def test_bad_city_spec_is_refused_by_name(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        CitySpec(**kwargs)  # type: ignore[arg-type]
