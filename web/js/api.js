// The daemon's API from the browser: REST with the bearer token, one-shot tickets for the
// websocket and the camera streams, and the JSON-RPC websocket with its telemetry.

const TOKEN_KEY = "graspd.token";
const PREFIX = "/api/v1/";

export class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

export class Api {
  constructor() {
    this.token = localStorage.getItem(TOKEN_KEY) || null;
    this.onUnauthorized = () => {};
  }

  get authed() {
    return this.token !== null;
  }

  setToken(token) {
    this.token = token || null;
    if (this.token) localStorage.setItem(TOKEN_KEY, this.token);
    else localStorage.removeItem(TOKEN_KEY);
  }

  async request(verb, path, body, token = this.token) {
    const headers = {};
    if (token) headers.Authorization = `Bearer ${token}`;
    const init = { method: verb, headers, cache: "no-store" };
    if (body !== undefined) {
      headers["Content-Type"] = "application/json";
      init.body = JSON.stringify(body);
    }
    let resp;
    try {
      resp = await fetch(PREFIX + path, init);
    } catch (e) {
      throw new ApiError(0, "offline", `the daemon did not answer (${e.message})`);
    }
    let data = null;
    try {
      data = await resp.json();
    } catch {
      data = null;
    }
    if (!resp.ok) {
      const err = data && data.error ? data.error : { code: "http_error", message: resp.statusText };
      const error = new ApiError(resp.status, err.code, err.message);
      if (resp.status === 401 && token === this.token) this.onUnauthorized(error);
      throw error;
    }
    return data;
  }

  get(path) { return this.request("GET", path); }
  post(path, body = {}) { return this.request("POST", path, body); }
  del(path) { return this.request("DELETE", path); }

  /** A one-shot ticket for ?token= on one route, ``scope`` ("ws", "cameras/left/stream" ...);
   * null when not logged in (reads are open). */
  async ticket(scope = "ws") {
    if (!this.token) return null;
    const r = await this.post("auth/ticket", { scope });
    return r.ticket;
  }

  /** Whether the daemon takes ``token`` (throws ApiError 401 if not). */
  async check(token) {
    await this.request("POST", "auth/ticket", {}, token);
  }
}

/** JSON-RPC 2.0 over /api/v1/ws, reconnecting; notifications go to ``onNotify``. */
export class Socket {
  constructor(api, { onNotify, onStatus, onOpen }) {
    this.api = api;
    this.onNotify = onNotify;
    this.onStatus = onStatus;
    this.onOpen = onOpen;
    this.ws = null;
    this.authed = false;
    this.pending = new Map();
    this.nextId = 1;
    this.backoff = 500;
    this.timer = null;
    this.generation = 0;
  }

  get open() {
    return this.ws !== null && this.ws.readyState === WebSocket.OPEN;
  }

  /** (Re)connect now, e.g. after a login; a connection already open is replaced. */
  async connect() {
    const gen = ++this.generation;
    clearTimeout(this.timer);
    if (this.ws) {
      const old = this.ws;
      this.ws = null;
      old.onclose = null;
      old.close(1000, "reconnecting");
    }
    this.onStatus("connecting");
    let ticket = null;
    try {
      ticket = await this.api.ticket();
    } catch (e) {
      if (e.status !== 401) {
        this.retry(gen);
        return;
      }
    }
    if (gen !== this.generation) return;
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const query = ticket ? `?token=${encodeURIComponent(ticket)}` : "";
    const ws = new WebSocket(`${scheme}://${location.host}${PREFIX}ws${query}`);
    this.ws = ws;
    ws.onopen = () => {
      this.backoff = 500;
      this.authed = ticket !== null;
      this.onStatus(this.authed ? "live" : "live-read");
      this.onOpen();
    };
    ws.onmessage = (ev) => this.receive(ev.data);
    ws.onclose = () => {
      if (this.ws !== ws) return;
      this.ws = null;
      this.authed = false;
      for (const { reject } of this.pending.values()) reject(new ApiError(0, "closed", "the websocket closed"));
      this.pending.clear();
      this.onStatus("offline");
      this.retry(gen);
    };
  }

  retry(gen) {
    if (gen !== this.generation) return;
    this.timer = setTimeout(() => this.connect(), this.backoff);
    this.backoff = Math.min(this.backoff * 2, 5000);
  }

  call(method, params = {}, timeoutMs = 10000) {
    if (!this.open) return Promise.reject(new ApiError(0, "offline", "the websocket is not open"));
    const id = this.nextId++;
    const promise = new Promise((resolve, reject) => {
      const timer = setTimeout(() => {
        this.pending.delete(id);
        reject(new ApiError(0, "timeout", `${method}: no reply`));
      }, timeoutMs);
      this.pending.set(id, {
        resolve: (v) => { clearTimeout(timer); resolve(v); },
        reject: (e) => { clearTimeout(timer); reject(e); },
      });
    });
    this.ws.send(JSON.stringify({ jsonrpc: "2.0", id, method, params }));
    return promise;
  }

  receive(text) {
    let msg;
    try {
      msg = JSON.parse(text);
    } catch {
      return;
    }
    for (const m of Array.isArray(msg) ? msg : [msg]) {
      if (m.method) {
        this.onNotify(m.method, m.params || {});
        continue;
      }
      const waiter = this.pending.get(m.id);
      if (!waiter) continue;
      this.pending.delete(m.id);
      if (m.error) {
        const d = m.error.data || {};
        waiter.reject(new ApiError(d.status || m.error.code, d.code || "rpc_error", m.error.message));
      } else {
        waiter.resolve(m.result);
      }
    }
  }
}

/** RFC 7396 merge patch applied to ``target`` in place (null removes a key). */
export function mergePatch(target, patch) {
  for (const [key, value] of Object.entries(patch)) {
    if (value === null) {
      delete target[key];
    } else if (typeof value === "object" && !Array.isArray(value)) {
      const base = target[key];
      const into = base && typeof base === "object" && !Array.isArray(base) ? base : {};
      target[key] = mergePatch(into, value);
    } else {
      target[key] = value;
    }
  }
  return target;
}
