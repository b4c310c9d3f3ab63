/** "Replay in 3D": asks the server to replay the session's recording in the Viser scene and shows the scene. */
import { post, type Schemas } from "../../api/client";
import { h } from "../../dom";
import { notice } from "../../ui/layout";

export function replayControl(sessionId: number): { button: HTMLButtonElement; panel: HTMLElement } {
  const panel = h("div", { class: "replay-panel", "data-testid": "replay-3d-panel" });
  const button = h("button", { type: "button", "data-testid": "replay-3d" }, "Replay in 3D");
  button.addEventListener("click", async () => {
    button.disabled = true;
    panel.replaceChildren(notice("Starting the replay…"));
    try {
      const { url } = await post<Schemas["ReplayPublic"]>("/viewer3d/replay", { session_id: sessionId });
      panel.replaceChildren(
        h("div", { class: "card viewer-card" }, h("h2", {}, "3D replay"), h("iframe", { class: "viewer3d", src: url, title: "3D view of the orthosis replaying this session", "data-testid": "replay-3d-view" })),
      );
    } catch (error) {
      const message = h("p", { class: "notice error", role: "alert", "data-testid": "replay-3d-message" }, `The 3D replay could not start: ${(error as Error).message}`);
      panel.replaceChildren(message);
    } finally {
      button.disabled = false;
    }
  });
  return { button, panel };
}
