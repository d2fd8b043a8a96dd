"""The thesis campaign: what to run (``plan``), running it (``execute``), the report
(``report``), effort matching (``effort``) and the thesis' tables (``data/``)."""
