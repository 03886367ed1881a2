"""Raw datasets in their official on-disk formats: readers, sources, and the synthetic city that writes them."""
