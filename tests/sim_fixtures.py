"""A small circuit for fast simulator tests: one box, one short round trip."""

TINY = """
name = "tiny"
round_trips = 1
[arena]
size = [4.6, 2.4]
[start]
pose = [0.8, 1.2, 0.0]
[[obstacle]]
name = "box"
rect = [2.0, 0.0, 2.4, 0.7]
[[obstacle]]
name = "goal_box"
rect = [4.0, 1.0, 4.3, 1.4]
[route]
outbound = [[1.6, 1.35], [2.4, 1.45], [3.1, 1.25]]
inbound = [[2.4, 1.45], [1.6, 1.35], [1.0, 1.2]]
[goal]
radius = 0.15
[home]
radius = 0.15
"""


def tiny_circuit(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY, encoding="utf-8")
    return p
