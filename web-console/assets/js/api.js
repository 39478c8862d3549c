// The server's HTTP and WebSocket API (docs/api.md), and the one place where failures become words
// for the operator. Every request that fails is reported through `notify` with the method, the path,
// the status and the server's own error text; callers still get the rejection to stop their work.

const PREFIX = "/api/v1";
const TOKEN_KEY = "occ-operator-token";

/** The operator token: `?token=` in the URL wins (and is remembered), else localStorage. */
export function loadToken() {
  const url = new URL(window.location.href);
  const fromUrl = url.searchParams.get("token");
  if (fromUrl) {
    localStorage.setItem(TOKEN_KEY, fromUrl);
    // Keep the token out of the address bar (and out of screenshots and browser history).
    url.searchParams.delete("token");
    window.history.replaceState(null, "", url.toString());
    return fromUrl;
  }
  return localStorage.getItem(TOKEN_KEY) || "";
}

export function saveToken(token) {
  if (token) localStorage.setItem(TOKEN_KEY, token);
  else localStorage.removeItem(TOKEN_KEY);
}

export class ApiError extends Error {
  constructor(method, path, status, detail) {
    super(status ? `${method} ${path} failed (${status}): ${detail}` : `${method} ${path} failed: ${detail}`);
    this.status = status;
    this.detail = detail;
  }
}

const listeners = new Set();
/** Messages for the operator: level is "info" | "ok" | "warning" | "error". */
export function notify(level, text) {
  for (const fn of listeners) fn(level, text);
}
export function onNotify(fn) {
  listeners.add(fn);
}

export class Api {
  constructor(token) {
    this.token = token;
  }

  /**
   * One request. `body` is sent as JSON unless it is a Blob/ArrayBuffer (sent as-is with `contentType`).
   * Resolves to the parsed JSON (or null for 204/empty); rejects with an ApiError that has already
   * been shown to the operator unless `quiet` is set.
   */
  async request(method, path, body, { quiet = false, contentType } = {}) {
    const headers = {};
    if (this.token) headers["Authorization"] = `Bearer ${this.token}`;
    let payload;
    if (body instanceof Blob || body instanceof ArrayBuffer) {
      payload = body;
      headers["Content-Type"] = contentType || "application/octet-stream";
    } else if (body !== undefined) {
      payload = JSON.stringify(body);
      headers["Content-Type"] = "application/json";
    }
    let response;
    try {
      response = await fetch(PREFIX + path, { method, headers, body: payload });
    } catch (e) {
      const err = new ApiError(method, PREFIX + path, 0, `the server cannot be reached (${e.message})`);
      if (!quiet) notify("error", err.message);
      throw err;
    }
    const text = await response.text();
    let data = null;
    if (text) {
      try {
        data = JSON.parse(text);
      } catch {
        data = text;
      }
    }
    if (!response.ok) {
      const detail = (data && data.error) || (typeof data === "string" && data) || response.statusText || "no detail";
      const err = new ApiError(method, PREFIX + path, response.status, detail);
      if (!quiet) notify("error", err.message);
      throw err;
    }
    return data;
  }

  get(path, opts) { return this.request("GET", path, undefined, opts); }
  post(path, body, opts) { return this.request("POST", path, body ?? {}, opts); }
  put(path, body, opts) { return this.request("PUT", path, body, opts); }
  del(path, opts) { return this.request("DELETE", path, undefined, opts); }
}

/**
 * The live socket: pushes every server message to `onMessage`, reconnects with back-off, and tells
 * `onState` ("open" | "closed" | "connecting") so the page can show whether what it shows is live.
 */
export class Live {
  constructor(token, onMessage, onState) {
    this.token = token;
    this.onMessage = onMessage;
    this.onState = onState;
    this.retry = 500;
    this.socket = null;
    this.stopped = false;
  }

  connect() {
    const proto = window.location.protocol === "https:" ? "wss:" : "ws:";
    const query = this.token ? `?token=${encodeURIComponent(this.token)}` : "";
    this.onState("connecting");
    const socket = new WebSocket(`${proto}//${window.location.host}${PREFIX}/ws${query}`);
    this.socket = socket;
    socket.onopen = () => {
      this.retry = 500;
      this.onState("open");
    };
    socket.onmessage = (event) => {
      let msg;
      try {
        msg = JSON.parse(event.data);
      } catch {
        notify("warning", "the server sent a live message that is not JSON; ignored");
        return;
      }
      this.onMessage(msg);
    };
    socket.onclose = () => {
      if (this.socket !== socket) return;
      this.onState("closed");
      if (!this.stopped) {
        setTimeout(() => this.connect(), this.retry);
        this.retry = Math.min(this.retry * 2, 8000);
      }
    };
    // An error is always followed by close, which reports it; nothing else to do here.
    socket.onerror = () => {};
  }

  send(msg) {
    if (this.socket && this.socket.readyState === WebSocket.OPEN) {
      this.socket.send(JSON.stringify(msg));
      return true;
    }
    return false;
  }

  /** Reconnects with another token (after the operator entered one). */
  reconnect(token) {
    this.token = token;
    const old = this.socket;
    this.socket = null;
    if (old) old.close();
    this.connect();
  }
}
