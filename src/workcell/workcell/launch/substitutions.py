"""Substitutions of the ROS 2 launch frontends: ``$(name arg ...)``, nestable.

Supported (as in launch / launch_ros):
  $(var NAME)                 a launch configuration (arg / let / include arg)
  $(env NAME [DEFAULT])       an environment variable; error if unset and no default
  $(optenv NAME [DEFAULT])    an environment variable, '' (or DEFAULT) if unset
  $(find-pkg-share PKG)       <prefix>/share/PKG through the ament index
  $(find-pkg-prefix PKG)      the package's install prefix
  $(dirname)                  directory of the launch file being read
  $(filename)                 path of the launch file being read
  $(anon NAME)                NAME with a per-launch unique suffix
  $(eval EXPR)                a Python expression over literals (restricted, no names)
  $(not X) $(and X Y) $(or X Y) $(equals A B) $(not-equals A B)   boolean helpers
Arguments are split like a shell (quotes group words); arguments may themselves contain
substitutions: ``$(find-pkg-share $(var pkg))``. ``$$(`` is not special; a literal ``$(``
cannot be written (as upstream). Anything else raises ConfigError naming the substitution.
"""

from __future__ import annotations

import ast
import os
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from workcell.errors import ConfigError

_ANON_SUFFIX = uuid.uuid4().hex[:8]


@dataclass
class SubstitutionContext:
    """What substitutions can see: launch configurations, the current file, the environment."""

    variables: dict[str, str] = field(default_factory=dict)
    filename: Path | None = None
    environ: Mapping[str, str] = field(default_factory=lambda: os.environ)
    find_prefix: Callable[[str], str] | None = None  # package -> prefix; default: ament index

    def child(self, filename: Path | None = None, scoped: bool = True) -> SubstitutionContext:
        """A context for an included file / group: a copy of the variables when scoped."""
        return SubstitutionContext(
            variables=dict(self.variables) if scoped else self.variables,
            filename=self.filename if filename is None else filename,
            environ=self.environ,
            find_prefix=self.find_prefix,
        )


def _prefix_of(ctx: SubstitutionContext, package: str) -> str:
    if ctx.find_prefix is not None:
        return ctx.find_prefix(package)
    from workcell.launch.resolve import package_prefix

    return package_prefix(package)


def _truthy(value: str, what: str) -> bool:
    v = value.strip().lower()
    if v in ("true", "1", "yes", "on"):
        return True
    if v in ("false", "0", "no", "off", ""):
        return False
    raise ConfigError(f"{what}: {value!r} is not a boolean (true/false)")


def _safe_eval(expr: str) -> str:
    """Evaluate a literal-only Python expression (numbers, strings, arithmetic, comparisons)."""
    try:
        tree = ast.parse(expr, mode="eval")
    except SyntaxError as exc:
        raise ConfigError(f"$(eval {expr}): not a valid expression ({exc.msg})") from None
    allowed = (
        ast.Expression, ast.BinOp, ast.UnaryOp, ast.BoolOp, ast.Compare, ast.IfExp, ast.Constant,
        ast.Add, ast.Sub, ast.Mult, ast.Div, ast.FloorDiv, ast.Mod, ast.Pow, ast.USub, ast.UAdd,
        ast.Not, ast.And, ast.Or, ast.Eq, ast.NotEq, ast.Lt, ast.LtE, ast.Gt, ast.GtE,
        ast.Tuple, ast.List,
    )
    for node in ast.walk(tree):
        if not isinstance(node, allowed):
            raise ConfigError(f"$(eval {expr}): only literals and operators are allowed here")
    value = eval(compile(tree, "<eval>", "eval"), {"__builtins__": {}}, {})  # noqa: S307 - literals only
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _apply(name: str, args: list[str], ctx: SubstitutionContext) -> str:
    n = len(args)

    def need(lo: int, hi: int) -> None:
        if not lo <= n <= hi:
            want = str(lo) if lo == hi else f"{lo}-{hi}"
            raise ConfigError(f"$({name} ...) takes {want} argument(s), got {n}: {args}")

    if name == "var":
        need(1, 1)
        if args[0] not in ctx.variables:
            known = ", ".join(sorted(ctx.variables)) or "none"
            raise ConfigError(f"$(var {args[0]}): launch argument {args[0]!r} is not set (known: {known})")
        return ctx.variables[args[0]]
    if name == "env":
        need(1, 2)
        if args[0] in ctx.environ:
            return ctx.environ[args[0]]
        if n == 2:
            return args[1]
        raise ConfigError(f"$(env {args[0]}): environment variable {args[0]!r} is not set and has no default")
    if name == "optenv":
        need(1, 2)
        return ctx.environ.get(args[0], args[1] if n == 2 else "")
    if name == "find-pkg-share":
        need(1, 1)
        return str(Path(_prefix_of(ctx, args[0])) / "share" / args[0])
    if name == "find-pkg-prefix":
        need(1, 1)
        return _prefix_of(ctx, args[0])
    if name in ("dirname", "filename"):
        need(0, 0)
        if ctx.filename is None:
            raise ConfigError(f"$({name}) used outside a launch file")
        return str(ctx.filename.parent if name == "dirname" else ctx.filename)
    if name == "anon":
        need(1, 1)
        return f"{args[0]}_{_ANON_SUFFIX}"
    if name == "eval":
        if not args:
            need(1, 1)
        return _safe_eval(" ".join(args))  # upstream quotes the expression; unquoted words are joined
    if name == "not":
        need(1, 1)
        return "false" if _truthy(args[0], "$(not)") else "true"
    if name in ("and", "or"):
        need(2, 2)
        a, b = _truthy(args[0], f"$({name})"), _truthy(args[1], f"$({name})")
        return "true" if (a and b if name == "and" else a or b) else "false"
    if name in ("equals", "not-equals"):
        need(2, 2)
        same = args[0] == args[1]
        return "true" if same == (name == "equals") else "false"
    raise ConfigError(f"unsupported substitution $({name} ...)")


def _find_close(text: str, start: int) -> int:
    """Index of the ')' that closes the '$(' whose body starts at ``start``."""
    depth, i, quote = 1, start, ""
    while i < len(text):
        c = text[i]
        if quote:
            if c == quote:
                quote = ""
        elif c in "'\"":
            quote = c
        elif text.startswith("$(", i):
            depth += 1
            i += 1
        elif c == "(":  # plain parentheses (e.g. in $(eval (1 + 2) * 3)) nest too
            depth += 1
        elif c == ")":
            depth -= 1
            if depth == 0:
                return i
        i += 1
    raise ConfigError(f"unbalanced '$(' in {text!r}")


def _split_words(body: str) -> list[str]:
    """Split a substitution body on whitespace outside quotes and nested ``$(...)``."""
    words: list[str] = []
    cur: list[str] = []
    i, quote, depth, started = 0, "", 0, False
    while i < len(body):
        c = body[i]
        if quote:
            if c == quote:
                quote = ""
            else:
                cur.append(c)
        elif depth == 0 and c in "'\"":
            quote, started = c, True
        elif body.startswith("$(", i):
            depth += 1
            cur.append("$(")
            started = True
            i += 2
            continue
        elif c == "(" and depth:
            depth += 1
            cur.append(c)
        elif c == ")" and depth:
            depth -= 1
            cur.append(c)
        elif c.isspace() and depth == 0:
            if started:
                words.append("".join(cur))
            cur, started = [], False
        else:
            cur.append(c)
            started = True
        i += 1
    if quote:
        raise ConfigError(f"$({body}): unclosed quote")
    if started:
        words.append("".join(cur))
    return words


def substitute(text: str, ctx: SubstitutionContext) -> str:
    """Replace every ``$(...)`` in ``text``; arguments are split first, then substituted."""
    if "$(" not in text:
        return text
    out: list[str] = []
    i = 0
    while True:
        j = text.find("$(", i)
        if j < 0:
            out.append(text[i:])
            break
        out.append(text[i:j])
        k = _find_close(text, j + 2)
        words = _split_words(text[j + 2 : k])
        if not words:
            raise ConfigError(f"empty substitution in {text!r}")
        name = substitute(words[0], ctx)
        out.append(_apply(name, [substitute(w, ctx) for w in words[1:]], ctx))
        i = k + 1
    return "".join(out)


def evaluate_condition(entity: Mapping, ctx: SubstitutionContext, what: str) -> bool:
    """The ``if`` / ``unless`` attributes of an entity (absent: True)."""
    if "if" in entity and not _truthy(substitute(str(entity["if"]), ctx), f"{what}: if"):
        return False
    if "unless" in entity and _truthy(substitute(str(entity["unless"]), ctx), f"{what}: unless"):
        return False
    return True
