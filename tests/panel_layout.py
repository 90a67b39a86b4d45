"""A stand-in for Blender's UILayout, to test what a panel's draw() shows without a window.

draw(panel_class, **context) runs the panel's draw() on a Layout and returns it. A Layout
records what it is asked to show: property names (``props``), labels (``labels``, as (text,
icon)) and operator buttons (``buttons``, as (idname, text, pressed, properties)).
row() and column() give sub-layouts of their own, kept in ``children`` in the order drawn,
each with its own ``enabled``; any other call (box(), split(), separator() ...) draws into
the same layout.
"""
from types import SimpleNamespace


class Layout:
    def __init__(self):
        self.props, self.labels, self.buttons, self.children = [], [], [], []
        self.enabled = True

    def prop(self, data, name, **kwargs):
        self.props.append(name)

    def label(self, text="", icon="NONE", **kwargs):
        self.labels.append((text, icon))

    def operator(self, idname, text="", depress=False, icon="NONE", **kwargs):
        properties = SimpleNamespace()
        self.buttons.append((idname, text, depress, properties))
        return properties

    def row(self, **kwargs):
        self.children.append(Layout())
        return self.children[-1]

    column = row

    def __getattr__(self, name):   # box(), split(), separator() ...: more of this layout
        if name.startswith("__"):
            raise AttributeError(name)
        return lambda *args, **kwargs: self

    def walk(self):
        """This layout and every sub-layout, depth first in the order drawn."""
        yield self
        for child in self.children:
            yield from child.walk()

    def all_props(self):
        return [name for layout in self.walk() for name in layout.props]

    def all_buttons(self):
        return [button for layout in self.walk() for button in layout.buttons]


def draw(panel_class, **context):
    """The Layout that ``panel_class.draw`` fills with the given context members."""
    layout = Layout()
    panel_class.draw(SimpleNamespace(layout=layout), SimpleNamespace(**context))
    return layout
