"""BehaviorTree.CPP-compatible behaviour trees, with nodes written in Python.

Load the XML trees you have for BehaviorTree.CPP (format 4), register Python functions and
classes as actions and conditions, and tick:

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

A node that raises fails the tick with :class:`BtError`, which names the node; the tree can
then be halted and ticked again.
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
