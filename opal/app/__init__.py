"""The application: the only place that wires ``opal``, ``tracking`` and ``mapping``."""
