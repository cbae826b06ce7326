# GitHub Actions: gate a pull request on the paper experiment's figures. Copy into
# .github/workflows/. Builds jointlab in Debian 12, starts its server, submits
# examples/ci/gate.json with its thresholds (examples/ci/gate.sh), publishes the JUnit report as
# a check with one test case per threshold, and uploads the plots and the badge.
name: jointlab gate

on:
  push:
  pull_request:

jobs:
  gate:
    runs-on: ubuntu-latest
    container: debian:12
    permissions:
      contents: read
      checks: write          # the JUnit report becomes a check run
      pull-requests: write   # ...and a comment on the pull request
    steps:
      - name: Tools the checkout needs
        run: apt-get update -qq && apt-get install -y -qq --no-install-recommends git ca-certificates curl sudo
      - uses: actions/checkout@v4
      - name: Set up and build
        run: ./scripts/setup.sh && ./scripts/build.sh
      - name: Submit the experiment and wait for its verdict
        run: JOINTLAB=build/jointlab examples/ci/gate.sh examples/ci/gate.json ci-out
      - name: Figures in the job summary
        if: always()
        run: |
          { echo '## jointlab gate'; echo '```'; cat ci-out/figures.txt; echo '```'; } >> "$GITHUB_STEP_SUMMARY"
      - name: Publish the JUnit report
        if: always()
        uses: mikepenz/action-junit-report@v4
        with:
          report_paths: ci-out/junit.xml
          check_name: jointlab thresholds
          require_tests: true
      - name: Upload the plots
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: jointlab-plots
          path: ci-out/
