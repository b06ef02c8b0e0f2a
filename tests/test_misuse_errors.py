"""States a user of the library can reach by calling it out of order are clear errors, not
``assert`` (which ``python -O`` strips, and whose AssertionError names no fix)."""

from __future__ import annotations

import pytest

from cdpr_ros.bags import BagError, BagWriter, MessageDefinitions, TopicSpec
from cdpr_ros.bags.definitions import definition_hash
from cdpr_ros.model.robot import load_robot
from cdpr_ros.rl.env import CDPRVecEnv, MultiRateVecEnv
from cdpr_ros.rl.task import TaskConfig

STRING = b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00"  # std_msgs/String "a", CDR


def test_a_closed_bag_writer_refuses_writes_topics_and_splits(tmp_path):
    _, msgdef, digest = MessageDefinitions().installed("std_msgs/msg/String")
    writer = BagWriter(tmp_path / "bag")
    writer.add_topic(TopicSpec("/s", "std_msgs/msg/String", msgdef, digest))
    writer.write("/s", 1, STRING)
    writer.close()
    closed = f"bag {tmp_path / 'bag'} is closed"
    with pytest.raises(BagError, match=closed):
        writer.write("/s", 2, STRING)
    with pytest.raises(BagError, match=closed):
        writer.add_topic(TopicSpec("/t", "std_msgs/msg/String", msgdef, digest))
    assert list(writer.topics) == ["/s"]  # the refused topic is not listed
    with pytest.raises(BagError, match=closed):
        writer.split()
    writer.close()  # closing twice stays harmless


@pytest.mark.parametrize("make", [
    lambda: CDPRVecEnv(2, seed=0),
    lambda: MultiRateVecEnv(2, [0.05, 0.1], load_robot(), TaskConfig(dt_obs=True), seed=0),
], ids=["CDPRVecEnv", "MultiRateVecEnv"])
def test_step_wait_before_step_async_is_a_runtime_error(make):
    env = make()
    env.reset()
    with pytest.raises(RuntimeError, match=r"step_wait\(\) before step_async\(\)"):
        env.step_wait()


def test_a_definition_without_a_hash_is_no_hash():
    """The narrowed except still covers both ways a stored definition has no hash."""
    assert definition_hash("a/msg/B", "int32 x=abc") == ""  # unparsable
    assert definition_hash("a/msg/B", "foo/Bar x") == ""  # a nested type it does not hold
    assert definition_hash("a/msg/B", "int32 x").startswith("RIHS01_")
