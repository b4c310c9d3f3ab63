/**
 * The session's live WebSocket, reconnected with backoff (`reconnectDelayMs`) whenever it closes, until
 * `close()` (page cleanup). Every parsed message and every state change goes to the callbacks.
 */
import { liveUrl } from "../../api/client";
import { reconnectDelayMs, type WsState } from "../../live/link_chain";
import { parseLiveMessage, type LiveMessage } from "../../live/messages";

export interface LiveSocketCallbacks {
  onMessage(message: LiveMessage, receivedMs: number): void;
  /** `retryAtMs`: when the next attempt is due (performance.now() clock), when closed. */
  onState(state: WsState, retryAtMs: number | null): void;
}

export class LiveSocket {
  private socket: WebSocket | null = null;
  private attempt = 0;
  private timer: number | undefined;
  private closed = false;
  /** Messages that were not understood (not JSON, unknown type). */
  unparsed = 0;

  constructor(
    private readonly sessionId: number,
    private readonly callbacks: LiveSocketCallbacks,
  ) {
    this.connect();
  }

  private connect(): void {
    if (this.closed) return;
    this.callbacks.onState("connecting", null);
    const socket = new WebSocket(liveUrl(this.sessionId));
    this.socket = socket;
    socket.onopen = () => {
      if (socket !== this.socket) return;
      this.attempt = 0;
      this.callbacks.onState("open", null);
    };
    socket.onmessage = (event: MessageEvent) => {
      if (socket !== this.socket || typeof event.data !== "string") return;
      const message = parseLiveMessage(event.data);
      if (message) this.callbacks.onMessage(message, performance.now());
      else this.unparsed++;
    };
    socket.onclose = () => {
      if (socket !== this.socket || this.closed) return;
      this.socket = null;
      const delay = reconnectDelayMs(this.attempt++, Math.random());
      this.callbacks.onState("closed", performance.now() + delay);
      this.timer = window.setTimeout(() => this.connect(), delay);
    };
    // An error is always followed by a close; the close handler reconnects.
    socket.onerror = () => undefined;
  }

  close(): void {
    this.closed = true;
    window.clearTimeout(this.timer);
    const socket = this.socket;
    this.socket = null;
    if (socket && socket.readyState <= WebSocket.OPEN) socket.close(1000, "page closed");
  }
}
