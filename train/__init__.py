"""Training, imported as ``modsnake_warp.train``: the presets (data, one file per stage), the PPO loop over rsl-rl,
A3C, and the stage drivers with their run-directory writer and progress lines."""
