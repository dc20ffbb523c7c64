// Replays a judged pair's two clips side by side (the annotator's page), on the label page's lockstep player.
import { PairPlayer } from "./pair_player.js";

const root = document.querySelector("[data-replay-player]");
if (root) {
  let player = null;
  for (const button of document.querySelectorAll("[data-replay]")) {
    button.addEventListener("click", () => {
      const d = button.dataset;
      root.hidden = false;
      if (!player) {
        player = new PairPlayer(root, { autoplay: true });
        root.querySelector("[data-action=play]").addEventListener("click", () => player.toggle());
        root.querySelector("[data-action=slow]").addEventListener("click", () => player.toggleSlow());
      }
      root.querySelector("[data-replay-caption]").textContent = d.caption;
      player.load({
        left: { video: d.left, poster: d.leftPoster || undefined },
        right: { video: d.right, poster: d.rightPoster || undefined },
        fps: Number(d.fps) || 30,
      });
      root.scrollIntoView({ block: "nearest" });
    });
  }
}
