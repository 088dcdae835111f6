"""Make the browser app's screenshots in docs/img/ (``python docs/make_screenshots.py``).

Starts ``dsguide serve`` on a free port, drives Debian's chromium with Playwright (a scripted
mouse) and saves: a guided VSDS trial with the force arrow, the tunnel left during a refinement,
the refined guidance, a box added in the scene editor, a study trial waiting for the hand, a second
page watching at 800x600, and the study's questionnaire.
"""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from playwright.sync_api import sync_playwright

IMG = Path(__file__).parent / "img"
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from page_pointer import press_along  # noqa: E402


def move(page, points, speed=0.25):
    press_along(page, points, speed)  # the browser tests' scripted mouse (tests/page_pointer.py)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.Popen(
            [sys.executable, "-m", "dsguide", "serve", "--port", "0", "--out", tmp], stderr=subprocess.PIPE, text=True
        )
        url = None
        while url is None:
            m = re.search(r"open (http://\S+/)", proc.stderr.readline())
            url = m.group(1) if m else None
        try:
            with sync_playwright() as p:
                b = p.chromium.launch(executable_path=shutil.which("chromium") or "/usr/bin/chromium", args=["--no-sandbox"])
                page = b.new_page(viewport={"width": 1400, "height": 800})
                page.goto(url)
                page.wait_for_function("window.dsguide && window.dsguide.guidance && window.dsguide.hello")
                # 1. a guided trial, half-way, the force arrow pulling back toward the reference
                page.click("#btn-start")
                page.wait_for_function("window.dsguide.state && window.dsguide.state.trial")
                ref = page.evaluate("window.dsguide.guidance.reference")
                k = len(ref) // 3
                move(page, ref[:k:4] + [[ref[k][0] + 0.02, ref[k][1] - 0.03]])
                time.sleep(0.5)
                page.screenshot(path=str(IMG / "app_guidance.png"))
                page.mouse.up()
                page.click("#btn-stop")
                # 2. the scene editor: a block on the reference (refinement case 2)
                page.click("#tabs button[data-tab=scene]")
                page.click("#btn-add-box")
                a, c = page.evaluate("(ps) => ps.map(p => window.dsguide.toScreen(p))", [[0.10, 0.45], [0.20, 0.33]])
                page.mouse.move(*a)
                page.mouse.down()
                page.mouse.move(*c, steps=8)
                page.mouse.up()
                page.wait_for_function("window.dsguide.scene.boxes.length === 5")
                time.sleep(0.4)
                page.screenshot(path=str(IMG / "app_scene.png"))
                page.click("#tabs button[data-tab=guide]")
                # 3. refinement: out of the tunnel, teaching a way under the block
                page.check("#refine")
                page.click("#btn-start")
                page.wait_for_function("window.dsguide.state && window.dsguide.state.trial")
                start = page.evaluate("window.dsguide.scene.starts.default")
                lower = [start, [0.0, 0.21], [0.06, 0.25], [0.12, 0.27], [0.20, 0.275], [0.26, 0.30]]
                move(page, lower, speed=0.2)
                time.sleep(0.4)
                page.screenshot(path=str(IMG / "app_refine.png"))
                move(page, [[0.26, 0.30], [0.34, 0.31], [0.42, 0.29], [0.42, 0.20], [0.40, 0.10], [0.40, 0.085]], speed=0.2)
                page.wait_for_function("window.dsguide.events.some(e => e.type === 'model_updated')", timeout=15000)
                page.mouse.up()
                time.sleep(0.5)
                page.screenshot(path=str(IMG / "app_refined.png"))
                # 4. study mode: the rules, and a trial waiting for the hand to take the handle
                page.click("#tabs button[data-tab=scene]")
                page.click("#boxes li:last-child button")  # the block goes, so that the study freezes the scene's own boxes
                page.wait_for_function("window.dsguide.scene.boxes.length === 4")
                page.click("#tabs button[data-tab=study]")
                page.fill("#participant", "P01")
                page.click("#btn-study")
                page.wait_for_function("window.dsguide.study && window.dsguide.study.participant === 'P01'")
                page.click("#btn-study-trial")
                page.wait_for_function("window.dsguide.state && window.dsguide.state.trial && window.dsguide.state.trial.waiting")
                time.sleep(0.4)
                page.screenshot(path=str(IMG / "app_study_begin.png"), full_page=True)
                page.click("#btn-study-void")
                # 5. a second page at 800x600: it watches (the first has the controls), the panel under the scene
                small = b.new_page(viewport={"width": 800, "height": 600})
                small.goto(url)
                small.wait_for_function("window.dsguide && window.dsguide.role === 'watch'")
                time.sleep(0.4)
                small.screenshot(path=str(IMG / "app_watch_800x600.png"))
                small.close()
                # 6. the questionnaire after a condition (shown directly for the screenshot: no trials run here)
                page.evaluate("document.getElementById('questionnaire').classList.remove('hidden')")
                text = "Participant P01 (subject 1) — step 6 of 13. Questions about condition 1."
                page.evaluate("(t) => { document.getElementById('study-step').textContent = t; }", text)
                page.locator("#tlx-scales input[type=range]").nth(0).fill("35")
                page.screenshot(path=str(IMG / "app_study.png"), full_page=True)
                b.close()
        finally:
            proc.send_signal(signal.SIGINT)
            proc.wait(20)
    print("wrote", ", ".join(str(p) for p in sorted(IMG.glob("app_*.png"))))


if __name__ == "__main__":
    main()
