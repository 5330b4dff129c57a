try:   # an interrupt while the package is imported: exit 130 without a traceback, as main() does later
    from vsc_ros.cli.main import main
except KeyboardInterrupt:
    import sys

    print("vsc-ros: interrupted", file=sys.stderr)
    raise SystemExit(130) from None

raise SystemExit(main())
