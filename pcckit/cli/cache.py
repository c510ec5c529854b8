"""pcckit cache: where the C build cache is (path), and removing pcckit's entries from it (clear)."""

from __future__ import annotations

from pcckit.cli.common import Parser, UsageError


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="cache_command", parser_class=Parser)
    sub.add_parser("path", help="print the cache folder").set_defaults(func=run)
    sub.add_parser("clear", help="remove pcckit's entries from the cache").set_defaults(func=run)


def run(args) -> int:
    from pcckit.native.cbuild import BuildError, cache_dir, clear_cache

    if args.cache_command == "clear":
        try:
            removed = clear_cache()
        except (OSError, BuildError) as exc:
            raise UsageError(f"cannot clear the cache {cache_dir()}: {getattr(exc, 'strerror', None) or exc}") from None
        print(f"{cache_dir()}: removed {len(removed)} pcckit entries")
        return 0
    print(cache_dir())
    return 0
