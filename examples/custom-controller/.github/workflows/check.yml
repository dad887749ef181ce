# Closed-loop requirements as a CI verdict: install auv-sim and this plug-in, run its contract tests,
# then `auv-sim check` the scenarios; the JUnit file and the step summary show each requirement.
name: closed-loop check
on: [push, pull_request]

jobs:
  check:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Install
        run: |
          python -m pip install --upgrade pip
          python -m pip install "auv-sim @ git+https://github.com/OWNER/auv-sim" pytest
          python -m pip install -e .
      - name: Contract tests
        run: python -m pytest -q tests
      - name: Requirements
        env:
          MUJOCO_GL: disable
        run: auv-sim check scenarios --junit check.xml --summary "$GITHUB_STEP_SUMMARY"
      - name: Keep the JUnit report
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: auv-sim-check
          path: check.xml
