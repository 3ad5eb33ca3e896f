"""Write docs/survey.md and docs/survey.schema.json from the survey parser's schema.

    .venv/bin/python tools/survey_docs.py
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import extension_package  # noqa: F401,E402  (the library as thermal_twin.thermal_addon)
from thermal_twin.thermal_addon.survey import docs as survey_docs  # noqa: E402


def main():
    (ROOT / "docs" / "survey.md").write_text(survey_docs.markdown())
    (ROOT / "docs" / "survey.schema.json").write_text(survey_docs.json_text())
    print("wrote docs/survey.md and docs/survey.schema.json")


if __name__ == "__main__":
    main()
