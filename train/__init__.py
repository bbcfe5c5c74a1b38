"""Training presets and the code that turns them into rsl-rl configs. Imported as ``modsnake_warp.train``."""
