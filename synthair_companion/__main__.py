from synthair_companion.cli import main

raise SystemExit(main())
