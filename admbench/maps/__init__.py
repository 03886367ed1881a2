"""HD maps behind one dataset-neutral API: lanes, the exact lane box query, drivable area."""
