"""Renderings of a tree: text, HTML for Jupyter (as thesis Fig. 2.4) and Graphviz DOT."""

from __future__ import annotations

import html

from .status import Status

__all__ = ["ascii_tree", "html_tree", "dot_tree", "STATUS_COLOURS"]

STATUS_COLOURS = {
    Status.SUCCESS: "#8bd17c",
    Status.FAILURE: "#f08080",
    Status.RUNNING: "#ffd966",
    Status.INVALID: "#e6e6e6",
}
ACTION_BORDER = "#2e7d32"  # action nodes: green (Fig. 2.4)
LOGIC_BORDER = "#ef6c00"  # logic nodes: orange


def _status(tree, node, statuses):
    """The node's status now, or in a replayed tick (``statuses``: uid -> Status)."""
    return node.status if statuses is None else statuses.get(node.uid, Status.INVALID)


def _label(node) -> str:
    extra = ""
    if hasattr(node, "max_retries"):
        extra = f" C={node.max_retries}"
    elif hasattr(node, "success_fraction"):
        extra = f" S={node.success_fraction:g}"
    elif hasattr(node, "times"):
        extra = f" x{node.times}"
    elif hasattr(node, "seconds"):
        extra = f" {node.seconds:g}s"
    return f"{node.name}{extra}"


def ascii_tree(tree, statuses=None) -> str:
    lines = []

    def walk(node, depth):
        lines.append(f"{'    ' * depth}{node.symbol} {_label(node)} [{_status(tree, node, statuses).value}]")
        for child in node.children:
            walk(child, depth + 1)

    walk(tree.root, 0)
    return "\n".join(lines)


def html_tree(tree, statuses=None, *, tick=None) -> str:
    def box(node):
        st = _status(tree, node, statuses)
        border = ACTION_BORDER if node.kind == "action" else LOGIC_BORDER
        radius = "14px" if node.kind == "action" else "3px"
        title = html.escape(f"{type(node).__name__}: {node.name} ({st.value})" + (f"\n{node.error}" if node.error else ""))
        return (f'<span title="{title}" style="display:inline-block;padding:2px 8px;margin:2px 0;'
                f'background:{STATUS_COLOURS[st]};border:2px solid {border};border-radius:{radius};'
                f'font:12px monospace">{html.escape(node.symbol)} {html.escape(_label(node))}'
                f' <b>{st.value.lower()}</b></span>')

    def walk(node):
        kids = "".join(f"<li>{walk(c)}</li>" for c in node.children)
        sub = f'<ul style="list-style:none;margin:0;padding-left:22px;border-left:1px dotted #999">{kids}</ul>' \
            if kids else ""
        return box(node) + sub

    legend = " ".join(
        f'<span style="background:{c};padding:1px 6px;border-radius:3px">{s.value.lower()}</span>'
        for s, c in STATUS_COLOURS.items())
    kinds = (f'<span style="border:2px solid {ACTION_BORDER};border-radius:14px;padding:0 6px">action</span> '
             f'<span style="border:2px solid {LOGIC_BORDER};border-radius:3px;padding:0 6px">logic</span>')
    return (f'<div style="font:12px sans-serif">{walk(tree.root)}'
            f'<div style="margin-top:6px;color:#555">{legend} &nbsp; {kinds} &nbsp; '
            f'tick {tree.tick_count if tick is None else tick}</div></div>')


def dot_tree(tree, statuses=None) -> str:
    lines = ["digraph behavior_tree {", '  node [fontname="Helvetica", fontsize=10, style=filled];']
    for node in tree.nodes:
        st = _status(tree, node, statuses)
        shape = "ellipse" if node.kind == "action" else "box"
        border = ACTION_BORDER if node.kind == "action" else LOGIC_BORDER
        label = f"{node.symbol} {_label(node)}\\n{st.value.lower()}".replace('"', "'")
        lines.append(f'  n{node.uid} [label="{label}", shape={shape}, color="{border}", '
                     f'fillcolor="{STATUS_COLOURS[st]}", penwidth=2];')
    for node in tree.nodes:
        for child in node.children:
            lines.append(f"  n{node.uid} -> n{child.uid};")
    lines.append("}")
    return "\n".join(lines)
