"""The example scenarios shipped with salvo (package data, so a `pip install` carries them):
`paper_strike.toml` (feet) and `helsinki_block.toml` (metres, footprints in `data/`)."""
