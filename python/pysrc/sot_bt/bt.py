"""BehaviorTree.CPP-compatible behaviour trees, with nodes written in Python.

Load the XML trees you have for BehaviorTree.CPP (format 4), register Python functions and
classes as actions, conditions and decorators, and tick:

>>> from sot_bt import bt
>>> f = bt.Factory()
>>> def greet(ctx):
...     ctx.set_output("said", "hello " + ctx.get_input("who"))
...     return "SUCCESS"
>>> f.register_action("Greet", greet, ports=[bt.input_port("who", "string"), bt.output_port("said", "string")])
>>> class Countdown:
...     def on_start(self, ctx):
...         self.left = ctx.get_input("n")
...         return "RUNNING"
...     def on_running(self, ctx):
...         self.left -= 1
...         return "SUCCESS" if self.left == 0 else "RUNNING"
...     @staticmethod
...     def provided_ports():
...         return [bt.input_port("n", "int", "3")]
>>> f.register_action("Countdown", Countdown)
>>> f.load_text('''<root BTCPP_format="4"><BehaviorTree ID="Main">
...   <Sequence><Greet who="world" said="{msg}"/><Countdown/></Sequence>
... </BehaviorTree></root>''')
>>> tree = f.create_tree()
>>> tree.tick_while_running(sleep=0.0)
'SUCCESS'
>>> tree.get("msg")
'hello world'

A decorator ticks its child through its context; ports of type ``vector`` are numpy
arrays (BehaviorTree.CPP's ``std::vector<double>``, ``"1;2;3"`` on the blackboard):

>>> import numpy as np
>>> def twice(ctx):
...     s = ctx.tick_child()
...     if s == "FAILURE":
...         ctx.reset_child()
...         s = ctx.tick_child()
...     return s
>>> f.register_decorator("Twice", twice)
>>> def scale(ctx):
...     ctx.set_output("out", 2 * ctx.get_input("v"))
...     return "SUCCESS"
>>> f.register_action("Scale", scale, ports=[bt.input_port("v", "vector"), bt.output_port("out", "vector")])
>>> f.load_text('''<root BTCPP_format="4"><BehaviorTree ID="Vec">
...   <Twice><Scale v="0.5;1;1.5" out="{goal}"/></Twice>
... </BehaviorTree></root>''')
>>> tree = f.create_tree("Vec")
>>> tree.tick_exactly_once()
'SUCCESS'
>>> tree.get_array("goal")
array([1., 2., 3.])

A node that raises fails the tick with :class:`BtError`, which names the node; the tree can
then be halted and ticked again. A node's context is valid only during its call.
"""

from ._native import (  # noqa: F401
    BtError,
    Factory,
    NodeContext,
    Tree,
    inout_port,
    input_port,
    output_port,
)

__all__ = [
    "BtError",
    "Factory",
    "NodeContext",
    "Tree",
    "inout_port",
    "input_port",
    "output_port",
]
