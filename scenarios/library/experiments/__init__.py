"""The library's experiment grids (``*.toml``, read by ``etswarm experiment NAME``): a package of
data, so that the wheel's package discovery finds it and ships its files."""
