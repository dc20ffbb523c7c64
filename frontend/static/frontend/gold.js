// The gold pool page's "make a gold pair" form: the two picked clips play side by side in the lockstep player.
import { PairPlayer } from "./pair_player.js";

const form = document.querySelector("[data-gold-form]");
const root = form?.querySelector("[data-gold-player]");
if (form && root) {
  const left = form.querySelector("select[name=left]");
  const right = form.querySelector("select[name=right]");
  const status = root.querySelector("[data-player-status]");
  const buttons = root.querySelectorAll("[data-action]");
  const url = (kind, id) => form.dataset[`${kind}Url`].replace(/\/0\/(video|poster)$/, `/${id}/$1`);
  let player = null;

  /** A still of one picked clip (or a hint) while the other side is empty. */
  const still = (side, id) => {
    const screen = root.querySelector(`[data-pane=${side}] [data-screen]`);
    if (!id) {
      const hint = document.createElement("p");
      hint.className = "screen-hint";
      hint.textContent = `Choose the ${side} clip`;
      screen.replaceChildren(hint);
      return;
    }
    const img = document.createElement("img");
    img.src = url("poster", id);
    img.alt = `First frame of the ${side} clip`;
    screen.replaceChildren(img);
  };

  const show = () => {
    const a = left.value;
    const b = right.value;
    if (!a || !b || a === b) {
      player?.destroy();
      player = null;
      still("left", a);
      still("right", b);
      for (const button of buttons) button.disabled = true;
      root.dataset.state = "idle";
      status.textContent = a && a === b ? "Pick two different clips." : "Choose both clips to play them together.";
      return;
    }
    if (!player) {
      player = new PairPlayer(root, { autoplay: true });
      for (const button of buttons) button.disabled = false;
    }
    root.dataset.state = "loading";
    status.textContent = "Loading both clips…";
    player
      .load({
        left: { video: url("video", a), poster: url("poster", a) },
        right: { video: url("video", b), poster: url("poster", b) },
        fps: Number(form.dataset.fps) || 30,
      })
      .then(
        (current) => {
          if (!current) return;
          root.dataset.state = "ready";
          status.textContent = "Both clips play together and loop; pause or slow them down to compare.";
        },
        () => {
          root.dataset.state = "error";
          status.textContent = "A clip could not be loaded; pick another one or reload the page.";
        },
      );
  };

  root.querySelector("[data-action=play]").addEventListener("click", () => player?.toggle());
  root.querySelector("[data-action=slow]").addEventListener("click", () => player?.toggleSlow());
  form.querySelector("[data-swap]").addEventListener("click", () => {
    [left.value, right.value] = [right.value, left.value];
    const better = form.querySelector("input[name=better]:checked");
    if (better && better.value !== "equal") {
      form.querySelector(`input[name=better][value=${better.value === "left" ? "right" : "left"}]`).checked = true;
    }
    show();
  });
  left.addEventListener("change", show);
  right.addEventListener("change", show);
  show();
}
