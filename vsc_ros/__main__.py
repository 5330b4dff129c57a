from vsc_ros.cli import main

raise SystemExit(main())
