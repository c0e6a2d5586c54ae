from navsuite.cli import main

raise SystemExit(main())
