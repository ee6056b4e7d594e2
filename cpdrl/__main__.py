from cpdrl.cli import main

raise SystemExit(main())
