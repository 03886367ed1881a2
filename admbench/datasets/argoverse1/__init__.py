"""Argoverse 1 motion forecasting: the official CSV files, folders and .tar.gz archives, read in place."""
