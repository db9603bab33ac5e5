from cassette_ray.driver import main

raise SystemExit(main())
