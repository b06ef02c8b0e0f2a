"""The parameter table on a real rclpy node: what a user's ``-p name:=value`` turns into."""

from __future__ import annotations

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node

from cdpr_ros.ros.params import Param, ParameterTable

TABLE = ParameterTable(
    Param("services", ["/a/start", "/a/stop"], "a list with a default"),
    Param("topics", [], "a list empty by default", array="string_array"),
    Param("rate", 10.0, "a number", low=0.0, high=100.0),
)


def values_with(*overrides: str) -> dict:
    context = Context()
    rclpy.init(args=["--ros-args", *[a for o in overrides for a in ("-p", o)]],
               context=context)
    try:
        node = Node("param_table_probe", context=context, start_parameter_services=False)
        try:
            return TABLE.declare(node)
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_defaults_and_overrides():
    assert values_with() == {"services": ["/a/start", "/a/stop"], "topics": [], "rate": 10.0}
    assert values_with("services:=[/b/start]", "rate:=2.5") == {
        "services": ["/b/start"], "topics": [], "rate": 2.5}


@pytest.mark.parametrize("name", ["services", "topics"])
def test_an_empty_list_from_the_command_line_is_an_empty_list(name):
    """rclpy leaves ``name:=[]`` unset (None); the table reads it as the user wrote it (the
    foxglove bridge with ``services:=[]`` died on iterating None)."""
    assert values_with(f"{name}:=[]")[name] == []
