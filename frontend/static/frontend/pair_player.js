// The pair player: two clips side by side that start, loop, pause and slow down together
// (lockstep, at most about one frame apart), plus the answer keys shared by the label page and
// the qualification test, so the test runs on the same player as real work.
//
// Markup it binds to (inside the player root):
//   [data-pane=left] / [data-pane=right]  each holding a [data-screen] box for the <video>
//   [data-action=play] / [data-action=slow]  optional buttons it keeps labelled
// The visible videos carry data-side="left" / "right". The root gets data-playing and data-slow,
// and data-watched="true" once both clips of the pair have played through to their end once.

/** HTMLMediaElement.HAVE_FUTURE_DATA: enough to play forward without stalling at once. */
const HAVE_FUTURE_DATA = 3;
/** How long a clip may take to become playable before it counts as failed. */
const READY_TIMEOUT_MS = 30_000;

let pool = null;

/** A hidden holder for videos that are loading ahead of being shown. */
function preloadPool() {
  if (!pool || !pool.isConnected) {
    pool = document.createElement("div");
    pool.className = "preload-pool";
    pool.setAttribute("aria-hidden", "true");
    document.body.append(pool);
  }
  return pool;
}

function makeVideo({ video, poster }) {
  const v = document.createElement("video");
  v.muted = true;
  v.defaultMuted = true;
  v.setAttribute("muted", "");
  v.playsInline = true;
  v.setAttribute("playsinline", "");
  v.disablePictureInPicture = true;
  v.preload = "auto";
  if (poster) v.poster = poster;
  v.src = video;
  return v;
}

/** Resolves when the video can play forward (readyState >= 3); rejects on a media error or timeout. */
function whenPlayable(v, timeoutMs = READY_TIMEOUT_MS) {
  return new Promise((resolve, reject) => {
    if (v.readyState >= HAVE_FUTURE_DATA) {
      resolve(v);
      return;
    }
    const events = ["loadeddata", "canplay", "canplaythrough", "progress"];
    const finish = (fn, arg) => {
      clearTimeout(timer);
      for (const e of events) v.removeEventListener(e, check);
      v.removeEventListener("error", failed);
      fn(arg);
    };
    const check = () => {
      if (v.readyState >= HAVE_FUTURE_DATA) finish(resolve, v);
    };
    const failed = () => finish(reject, new Error(`The clip ${v.currentSrc || v.src} could not be loaded.`));
    const timer = setTimeout(
      () => finish(reject, new Error(`The clip ${v.src} did not load within ${timeoutMs / 1000} s.`)),
      timeoutMs,
    );
    for (const e of events) v.addEventListener(e, check);
    v.addEventListener("error", failed);
  });
}

/** Whether the video can seek to time t now (a server without Range support allows only the start). */
function seekable(v, t) {
  const r = v.seekable;
  for (let i = 0; i < r.length; i++) if (r.start(i) <= t && t <= r.end(i)) return true;
  return false;
}

function releaseVideo(v) {
  v.pause();
  v.removeAttribute("src");
  v.load();
  v.remove();
}

/**
 * Start loading a pair's two clips in hidden videos, to hand to PairPlayer.load later.
 * @param {{left: {video: string, poster?: string}, right: {video: string, poster?: string}}} pair
 * @returns {{left: HTMLVideoElement, right: HTMLVideoElement, ready: Promise, discard: () => void}}
 */
export function preloadPair(pair) {
  const holder = preloadPool();
  const left = makeVideo(pair.left);
  const right = makeVideo(pair.right);
  holder.append(left, right);
  const ready = Promise.all([whenPlayable(left), whenPlayable(right)]);
  ready.catch(() => {}); // reported to whoever awaits it; never an unhandled rejection here
  let used = false;
  return {
    left,
    right,
    ready,
    /** Hand the videos over (once). */
    take() {
      if (used) throw new Error("These preloaded clips were already used.");
      used = true;
      return { left, right, ready };
    },
    /** Drop the videos, when the pair will never be shown. */
    discard() {
      if (used) return;
      used = true;
      releaseVideo(left);
      releaseVideo(right);
    },
  };
}

/** Plays two clips in lockstep. The left video is the master clock; the right one follows it. */
export class PairPlayer {
  /**
   * @param {HTMLElement} root  the element with data-pair-player
   * @param {{autoplay?: boolean, onready?: (player: PairPlayer) => void, onerror?: (err: Error) => void}} options
   */
  constructor(root, { autoplay = true, onready = null, onerror = null } = {}) {
    this.root = root;
    root.pairPlayer = this; // for the browser tests and the console
    this.autoplay = autoplay;
    this.onready = onready;
    this.onerror = onerror;
    this.screens = {
      left: root.querySelector("[data-pane=left] [data-screen]"),
      right: root.querySelector("[data-pane=right] [data-screen]"),
    };
    this.left = null;
    this.right = null;
    this.fps = 30;
    this.slow = false;
    this.playing = false; // what the viewer asked for; the videos follow it
    this.isReady = false;
    this.readyAt = null; // performance.now() when both clips became playable
    this.loops = 0;
    this.corrections = 0;
    this.ready = Promise.resolve(false);
    this.isWatched = false; // both clips of this pair have played through once
    this.watched = Promise.resolve(false); // resolves (true) when they have
    this._watchedResolve = null;
    this._gen = 0;
    this._restarting = false;
    this._nudging = false;
    this._seekLead = 0; // seconds (wall clock) a follower seek lags behind, learnt from the last one
    this._endTimer = 0;
    this._raf = 0;
    this._onEnded = this._onEnded.bind(this);
    this._tick = this._tick.bind(this);
    this._buttons = {
      play: root.querySelector("[data-action=play]"),
      slow: root.querySelector("[data-action=slow]"),
    };
    this._syncUi();
  }

  /**
   * Show a pair: adopt its preloaded videos (or start loading them) and play once both are ready.
   * @param {{left, right, fps?: number, duration_s?: number}} pair
   * @param {ReturnType<typeof preloadPair>} [preloaded]
   * @returns {Promise<boolean>} true once both clips are ready, false if another pair replaced this one first
   */
  load(pair, preloaded = null) {
    const gen = ++this._gen;
    this._detach();
    const { left, right, ready } = (preloaded || preloadPair(pair)).take();
    this.fps = pair.fps || 30;
    this.left = left;
    this.right = right;
    for (const [side, v] of [["left", left], ["right", right]]) {
      v.dataset.side = side;
      v.setAttribute("aria-label", `${side} clip`);
      v.playbackRate = this.rate;
      v.defaultPlaybackRate = this.rate;
      v.addEventListener("ended", this._onEnded);
      this.screens[side].replaceChildren(v);
    }
    this.isReady = false;
    this.readyAt = null;
    this.loops = 0;
    this.isWatched = false;
    this.root.dataset.watched = "false";
    this.watched = new Promise((resolve) => {
      this._watchedResolve = resolve;
    });
    this._nudging = false;
    this.playing = this.autoplay;
    this._syncUi();
    this.ready = ready.then(
      () => {
        if (gen !== this._gen) return false;
        this.isReady = true;
        this.readyAt = performance.now();
        if (this.playing) this._start();
        this.onready?.(this);
        return true;
      },
      (err) => {
        if (gen !== this._gen) return false;
        this.onerror?.(err);
        throw err;
      },
    );
    this.ready.catch(() => {});
    if (!this._raf) this._raf = requestAnimationFrame(this._tick);
    return this.ready;
  }

  /** The playback rate both clips run at: 1, or 0.5 in slow motion. */
  get rate() {
    return this.slow ? 0.5 : 1;
  }

  play() {
    this.playing = true;
    this._syncUi();
    if (this.isReady) this._start();
  }

  pause() {
    this.playing = false;
    this._syncUi();
    if (!this.left) return;
    this.left.pause();
    this.right.pause();
    if (this._nudging) {
      this.right.playbackRate = this.rate;
      this._nudging = false;
    }
    // Show the same frame on both sides while paused.
    const t = this.left.currentTime;
    if (!this.left.ended && Math.abs(this.right.currentTime - t) > 0.25 / this.fps && seekable(this.right, t)) {
      this.right.currentTime = this.left.currentTime;
    }
  }

  toggle() {
    if (this.playing) this.pause();
    else this.play();
  }

  /** Switch both clips between normal speed and 0.5x slow motion. */
  toggleSlow() {
    this.slow = !this.slow;
    this._nudging = false;
    for (const v of [this.left, this.right]) {
      if (!v) continue;
      v.defaultPlaybackRate = this.rate;
      v.playbackRate = this.rate;
    }
    this._syncUi();
  }

  /** Stop and release the videos; the player can load another pair afterwards. */
  destroy() {
    this._gen++;
    this._detach();
    cancelAnimationFrame(this._raf);
    this._raf = 0;
  }

  _detach() {
    clearTimeout(this._endTimer);
    this._restarting = false;
    for (const v of [this.left, this.right]) {
      if (!v) continue;
      v.removeEventListener("ended", this._onEnded);
      releaseVideo(v);
    }
    this.left = this.right = null;
    this.isReady = false;
  }

  /** Both clips reached their end (the moment they loop): the pair has been watched once. */
  _markWatched() {
    if (this.isWatched || !this.left) return;
    this.isWatched = true;
    this.root.dataset.watched = "true";
    this._watchedResolve?.(true);
  }

  /** Start both from where they are (from the top if they ended), aligned first. */
  async _start() {
    const { left, right } = this;
    if (!left || this._restarting) return;
    if (left.ended || right.ended || left.currentTime >= this._duration() - 0.5 / this.fps) {
      this._restart();
      return;
    }
    if (Math.abs(right.currentTime - left.currentTime) > 0.5 / this.fps && seekable(right, left.currentTime)) {
      right.currentTime = left.currentTime;
    }
    await this._playBoth();
  }

  async _playBoth() {
    const { left, right } = this;
    try {
      await Promise.all([left.play(), right.play()]);
    } catch (err) {
      // A play() interrupted by a pause or a new pair is expected; anything else is worth a log line.
      if (err?.name !== "AbortError") console.warn("pair player:", err);
    }
  }

  _duration() {
    const d = Math.min(this.left?.duration || Infinity, this.right?.duration || Infinity);
    return Number.isFinite(d) ? d : Infinity;
  }

  /** One clip reached its end: when both have, seek both to the start and play them together. */
  _onEnded() {
    if (!this.playing || this._restarting) return;
    clearTimeout(this._endTimer);
    if (this.left.ended && this.right.ended) {
      this._restart();
    } else {
      // The other is normally a few milliseconds from its end (the frame loop handles the rest);
      // if it stalled, or animation frames are throttled, do not wait for it long.
      this._endTimer = setTimeout(() => this.playing && (this.left.ended || this.right.ended) && this._restart(), 250);
    }
  }

  /** Seek both to the start and play them together; fromEnd: they got there by playing to the end. */
  async _restart(fromEnd = true) {
    const gen = this._gen;
    const { left, right } = this;
    if (!left || this._restarting) return;
    if (fromEnd) this._markWatched();
    this._restarting = true;
    clearTimeout(this._endTimer);
    left.pause();
    right.pause();
    const seeked = (v) =>
      new Promise((resolve) => {
        v.addEventListener("seeked", resolve, { once: true });
        v.currentTime = 0;
      });
    await Promise.all([seeked(left), seeked(right)]);
    if (gen !== this._gen) return;
    this._restarting = false;
    if (this._nudging) {
      right.playbackRate = this.rate;
      this._nudging = false;
    }
    if (!this.playing) return;
    this.loops += 1;
    await this._playBoth();
  }

  /** Each animation frame: keep the follower within half a frame of the master, and loop them together. */
  _tick() {
    this._raf = requestAnimationFrame(this._tick);
    const { left: m, right: f } = this;
    if (!m || !this.isReady || !this.playing || this._restarting) return;
    if (m.seeking || f.seeking) return;
    const frame = 1 / this.fps;
    const duration = this._duration();
    if (m.ended && f.ended) {
      this._restart();
      return;
    }
    if (m.ended) {
      // The follower is behind: let it finish its last frame, or start both over now if it is further back.
      if (duration - f.currentTime > frame) this._restart();
      return;
    }
    if (f.ended) {
      // The follower ran ahead to the end: put it back where the master is.
      if (duration - m.currentTime > frame && seekable(f, m.currentTime)) {
        f.currentTime = m.currentTime;
        f.play().catch(() => {});
        this.corrections += 1;
      }
      return;
    }
    if (m.paused || f.paused) {
      // Paused behind our back (for example a background tab): resume both together.
      m.pause();
      f.pause();
      this._start();
      return;
    }
    const drift = f.currentTime - m.currentTime;
    if (Math.abs(drift) > frame / 2) {
      if (seekable(f, m.currentTime)) {
        this._seekFollower();
      } else if (Math.abs(drift) > 4 * frame) {
        this._restart(false); // the start is always seekable: begin both again together
        return;
      } else {
        // A server without HTTP Range requests makes the clip unseekable: catch up by speed instead.
        f.playbackRate = this.rate * (drift < 0 ? 1.15 : 0.85);
        this._nudging = true;
      }
      this.corrections += 1;
    } else if (this._nudging && Math.abs(drift) < frame / 4) {
      f.playbackRate = this.rate;
      this._nudging = false;
    }
  }

  /**
   * Seek the follower to where the master will be once the seek is done: a seek takes a few
   * milliseconds while the master plays on, so aim ahead by the latency measured last time.
   */
  _seekFollower() {
    const { left: m, right: f } = this;
    const target = Math.min(m.currentTime + this._seekLead * this.rate, this._duration() - 0.5 / this.fps);
    f.currentTime = target;
    f.addEventListener(
      "seeked",
      () =>
        requestAnimationFrame(() => {
          if (this.right !== f || m.paused || f.paused) return;
          const behind = (m.currentTime - f.currentTime) / this.rate;
          this._seekLead = Math.min(0.15, Math.max(0, this._seekLead + behind));
        }),
      { once: true },
    );
  }

  _syncUi() {
    this.root.dataset.playing = String(this.playing);
    this.root.dataset.slow = String(this.slow);
    const { play, slow } = this._buttons;
    if (play) {
      play.querySelector("[data-label]").textContent = this.playing ? "Pause" : "Play";
      play.setAttribute("aria-pressed", String(!this.playing));
    }
    if (slow) slow.setAttribute("aria-pressed", String(this.slow));
  }
}

/** Keys of the comparison pages: what each does. */
export const KEYS = {
  ArrowLeft: "left",
  ArrowRight: "right",
  ArrowDown: "equal",
  "=": "equal",
  x: "cant_tell",
  " ": "play",
  s: "slow",
  i: "instructions",
};

function isTyping(el) {
  return el instanceof HTMLElement && (el.isContentEditable || el.matches("input, textarea, select"));
}

/**
 * Listen for the comparison keys on the document.
 * @param {(action: string, event: KeyboardEvent) => boolean | void} onAction  returns false when the key was not used
 * @returns {() => void} a function that stops listening
 */
export function bindPairKeys(onAction) {
  const keydown = (e) => {
    if (e.defaultPrevented || e.repeat || e.ctrlKey || e.altKey || e.metaKey || e.isComposing) return;
    if (isTyping(e.target)) return;
    const key = e.key.length === 1 ? e.key.toLowerCase() : e.key;
    // Shift is a modifier too, except where a layout needs it to type "=".
    if (e.shiftKey && key !== "=") return;
    const action = KEYS[key];
    if (!action) return;
    if (onAction(action, e) === false) return;
    e.preventDefault();
  };
  // Space on a focused button would also "click" it on key up: the keydown above already acted.
  const keyup = (e) => {
    if (e.key === " " && e.target instanceof HTMLButtonElement) e.preventDefault();
  };
  document.addEventListener("keydown", keydown);
  document.addEventListener("keyup", keyup);
  return () => {
    document.removeEventListener("keydown", keydown);
    document.removeEventListener("keyup", keyup);
  };
}

/** Show a short message in the page's [data-toasts] area; it goes away by itself. */
export function toast(container, message, { kind = "info", ms = 6000 } = {}) {
  if (!container) return;
  const el = document.createElement("div");
  el.className = `toast toast-${kind}`;
  el.setAttribute("role", kind === "error" ? "alert" : "status");
  el.textContent = message;
  container.append(el);
  setTimeout(() => el.remove(), ms);
}

/** Open or close an instructions <dialog>, and wire its close button. */
export function instructionsToggle(dialog, open) {
  if (!dialog) return;
  const want = open ?? !dialog.open;
  if (want && !dialog.open) dialog.showModal();
  else if (!want && dialog.open) dialog.close();
}
