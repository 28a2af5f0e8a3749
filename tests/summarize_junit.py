#!/usr/bin/env python3
"""Prints 'tests: N passed, N failed, N skipped' from meson's JUnit log; exits 1 if any failed or none ran."""
import sys
import xml.etree.ElementTree as ET

def main(path):
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as e:
        print(f"summarize_junit: {path}: {e}", file=sys.stderr)
        return 1
    passed = failed = skipped = 0
    for suite in root.iter("testsuite"):
        cases = suite.findall("testcase")
        # meson writes one suite per test executable; gtest executables carry their cases inside.
        for case in cases:
            if case.find("failure") is not None or case.find("error") is not None:
                failed += 1
            elif case.find("skipped") is not None:
                skipped += 1
            else:
                passed += 1
    print(f"tests: {passed} passed, {failed} failed, {skipped} skipped")
    return 0 if failed == 0 and passed > 0 else 1

if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "build/meson-logs/testlog.junit.xml"))
