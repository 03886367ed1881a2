"""The official forecasting metrics, one module per benchmark definition (numpy, vectorised)."""
