"""Argoverse 2 motion forecasting: scenario Parquet files and their map archives, read in place."""
