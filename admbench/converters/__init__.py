"""Raw Argoverse 1 files in, scene shards out: readers, HD map, synthetic city, local frames, writers."""
