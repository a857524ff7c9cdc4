"""``refsim methods``: the installed methods and the plugins they come from."""
from __future__ import annotations


def add_parser(sub) -> None:
    sub.add_parser("methods", help="list installed methods and their plugins").set_defaults(func=cmd_methods)


def cmd_methods(a) -> int:
    from ..registry import methods
    table = methods()
    width = max((len(k) for k in table), default=4)
    for name, (cls, plugin) in sorted(table.items()):
        src = f"plugin {plugin} ({cls.__module__.split('.')[0]})"
        print(f"{name:<{width}}  {src:<34} {getattr(cls, 'description', '')}")
    return 0


