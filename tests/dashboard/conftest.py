"""The dashboard's page tests share one headless Chromium (a launch costs seconds on this machine)."""
import os

import pytest

CHROMIUM = os.environ.get("SBD_CHROMIUM", "/usr/bin/chromium")  # Debian's chromium package
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def unavailable(reason):
    """No browser here: a failure in CI (it must install one), a skip elsewhere."""
    if os.environ.get("CI"):
        pytest.fail(f"the dashboard's browser test cannot run: {reason}. .ci/run must install it.", pytrace=False)
    pytest.skip(reason)


def without_raised_priority(executable: str, folder) -> str:
    """A launcher of ``executable`` that may not raise its own priority: Chromium run as root renices its browser
    and GPU processes to -8, which a suite run under ``nice`` must not do on a machine where others measure.
    Where ``setpriv`` (util-linux) is missing or may not drop the capability, the executable itself."""
    import shutil
    import subprocess

    setpriv = shutil.which("setpriv")
    drop = "--bounding-set -sys_nice --inh-caps -sys_nice"
    if setpriv is None or subprocess.run([setpriv, *drop.split(), "--", "true"], capture_output=True).returncode:
        return executable
    launcher = folder / "chromium"
    launcher.write_text(f'#!/bin/sh\nexec {setpriv} {drop} -- {executable} "$@"\n')
    launcher.chmod(0o755)
    return str(launcher)


@pytest.fixture(scope="session")
def chromium(tmp_path_factory):
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        unavailable("Python Playwright is not installed (pip install playwright; the browser is Debian's "
                    "chromium, never `playwright install`)")
    if not os.path.exists(CHROMIUM):
        unavailable(f"no Chromium at {CHROMIUM} (apt-get install chromium)")
    with sync_playwright() as pw:
        executable = without_raised_priority(CHROMIUM, tmp_path_factory.mktemp("chromium"))
        b = pw.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def browser(chromium):
    """The shared browser. The pages a test opened (each in its own context) close after it, so none keeps
    drawing through the next test."""
    yield chromium
    for context in list(chromium.contexts):
        context.close()
