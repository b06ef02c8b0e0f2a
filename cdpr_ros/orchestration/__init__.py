"""Process orchestration: the node graph as processes (tests, demo, bag recording)."""
