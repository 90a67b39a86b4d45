"""Render farms and clusters: the Flamenco job type and the Dask frame renderer (docs/farm.md)."""
