"""The conversion job: raw scenes -> HiVT local frames -> shards, parallel, partitioned and resumable."""
