"""A stand-in for a panel's layout, so that the tests draw the add-on's panels without a window."""

from __future__ import annotations

from types import SimpleNamespace


class PanelLayout:
    """Takes every call a panel's ``draw`` makes and keeps what it shows, in order: the labels, the properties
    (``props``, with ``editable`` beside them: a row whose ``enabled`` is False greys out what is drawn in it)
    and the lists (``lists``: list type, collection, active index property)."""

    def __init__(self, parent: PanelLayout | None = None):
        if parent is None:
            self.labels, self.props, self.editable, self.lists = [], [], [], []
            self.enabled = True
        else:  # a row or column: what it shows goes to the panel's lists, greyed out where its parent is
            self.labels, self.props, self.editable, self.lists = parent.labels, parent.props, parent.editable, parent.lists
            self.enabled = parent.enabled

    def row(self, **_k):
        return PanelLayout(self)

    column = box = grid_flow = row

    def label(self, text="", **_k):
        self.labels.append(text)

    def prop(self, _data, name, *_search, **_k):
        self.props.append(name)
        self.editable.append(bool(self.enabled))

    prop_search = prop

    def template_list(self, list_type, _list_id, _data, collection, _active_data, active, **_k):
        self.lists.append((list_type, collection, active))

    def operator(self, *_a, **_k):
        return SimpleNamespace()

    def __getattr__(self, name):  # separator, split...: taken, nothing kept
        if name.startswith("__"):
            raise AttributeError(name)
        return lambda *_a, **_k: self
