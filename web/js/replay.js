// Replay of a stored flight. The samples come from `GET /api/flights/{id}/samples`
// (so the scrubber can jump anywhere); the horizons and events come from the
// replay stream (`/ws/replay/{id}`) read at its fastest speed in the background.
// Playback itself runs on the page's clock: play/pause, speed and seek are local.

const FAST = 1000; // the replay stream's largest speed: a 2-minute flight in 0.12 s

function lastAtOrBefore(list, t) {
  // Binary search on ascending `.t`; -1 if every entry is later.
  let lo = 0; let hi = list.length - 1; let ans = -1;
  while (lo <= hi) {
    const mid = (lo + hi) >> 1;
    if (list[mid].t <= t) { ans = mid; lo = mid + 1; } else hi = mid - 1;
  }
  return ans;
}

export class Replay {
  constructor(api, flight, samples) {
    this.api = api;
    this.flight = flight;
    this.samples = samples.slice().sort((a, b) => a.t - b.t);
    this.horizons = [];
    this.events = [];
    this.t0 = this.samples.length ? this.samples[0].t : 0;
    this.t1 = this.samples.length ? this.samples[this.samples.length - 1].t : 0;
    this.cursor = this.t0;
    this.playing = false;
    this.speed = 1;
    this.stream = null;
  }

  /** Loads a flight's samples and starts collecting its horizons. */
  static async load(api, flight) {
    const samples = await api.flightSamples(flight.id);
    const r = new Replay(api, flight, samples);
    r.stream = api.replayStream(flight.id, FAST, {
      onMessage: (m) => {
        if (m.type === 'horizon') r.horizons.push({ t: m.t, predicted: m.predicted });
        else if (m.type === 'event') r.events.push(m);
      },
      onClose: () => { r.horizons.sort((a, b) => a.t - b.t); r.stream = null; },
    });
    return r;
  }

  close() {
    if (this.stream) this.stream.close();
    this.stream = null;
  }

  play() {
    if (this.cursor >= this.t1) this.cursor = this.t0;
    this.playing = true;
  }

  pause() { this.playing = false; }

  seek(t) { this.cursor = Math.min(this.t1, Math.max(this.t0, t)); }

  /** Advances the cursor by `dtSecs` of page time. */
  advance(dtSecs) {
    if (!this.playing) return;
    this.cursor = Math.min(this.t1, this.cursor + dtSecs * this.speed);
    if (this.cursor >= this.t1) this.playing = false;
  }

  /** What to draw at the cursor. */
  frame() {
    const i = lastAtOrBefore(this.samples, this.cursor);
    const shown = this.samples.slice(0, i + 1);
    const cur = i >= 0 ? this.samples[i] : null;
    const hi = lastAtOrBefore(this.horizons, this.cursor);
    return {
      sample: cur,
      trail: shown.map((s) => [s.x, s.y]),
      desiredPath: this.samples.map((s) => s.desired),
      horizon: hi >= 0 ? this.horizons[hi].predicted : null,
      shown,
    };
  }
}
