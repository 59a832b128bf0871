"""The DAgger loop (the paper's Algorithm 1) and what it stands on: a run's settings
(`config.DaggerConfig`, plain data without torch), its versioned identity (`identity`), task names
into environment factories (`environments`), episodes in lockstep (`rollout`), the loop itself for
a group of runs (`dagger`, also importable as `dropdagger.dagger`) and a run's folder (`runs`).
"""
