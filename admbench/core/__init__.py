"""Cross-cutting runtime pieces that every room may use: atomic writes, device choice, provenance."""
