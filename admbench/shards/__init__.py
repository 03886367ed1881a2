"""The shard format: manifest, Parquet and MCAP shard files, their schemas, verification and inspection."""
