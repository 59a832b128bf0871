"""Results read back and drawn, without torch or MuJoCo: lines, means and the published curves
(`curves`), the paper's claims and their checks (`claims`, `report`, `seeds`), the trade-off's
conditions (`tradeoff`), figures (`plotting`, `fans`, `frontier`, `styles`), pictures of the room
(`drawing`) and videos of episodes (`animation`, which drives a rollout).
"""
