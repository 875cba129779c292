"""Screenshot the real Rerun viewer on a recording, headless.

Spawns ``rerun --headless`` (Rerun 0.41's offscreen viewer), opens the
recording with its stored layout, waits for it to load and saves what the
viewer draws (1920 x 1080) as a PNG: this is how docs/recording-viewer.png
is made.

    python scripts/viewer_screenshot.py RUN.rrd OUT.png [--wait 20]

The viewer needs a Vulkan adapter. On a machine without a GPU, Mesa's
software one (lavapipe) will do, and it need not be installed system-wide.
On Debian 12::

    apt-get download mesa-vulkan-drivers libvulkan1
    for deb in *.deb; do dpkg -x "$deb" /tmp/lvp; done
    sed -i 's#/usr/lib#/tmp/lvp/usr/lib#' /tmp/lvp/usr/share/vulkan/icd.d/lvp_icd.x86_64.json
    export LD_LIBRARY_PATH=/tmp/lvp/usr/lib/x86_64-linux-gnu
    export VK_ICD_FILENAMES=/tmp/lvp/usr/share/vulkan/icd.d/lvp_icd.x86_64.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from rerun.experimental import ViewerClient


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rrd", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--wait", type=float, default=20.0, help="seconds to let the viewer load and draw")
    parser.add_argument("--port", type=int, default=9877, help="the viewer's gRPC port (9876 is Rerun's default)")
    ns = parser.parse_args()
    if not ns.rrd.is_file():
        sys.exit(f"viewer_screenshot: no recording at {ns.rrd}")
    viewer = ViewerClient.spawn(headless=True, port=ns.port, hide_welcome_screen=True)
    try:
        viewer.open(str(ns.rrd.resolve()))
        time.sleep(ns.wait)  # the viewer answers before the file is read in and drawn
        viewer.save_screenshot(str(ns.out.resolve()))
    except ConnectionError as err:
        sys.exit(f"viewer_screenshot: the viewer did not answer ({err}); without a Vulkan adapter it stops "
                 "at start-up, see this script's docstring")
    finally:
        viewer.quit()
    print(f"wrote {ns.out}")


if __name__ == "__main__":
    main()
