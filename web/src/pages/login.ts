/** Sign in: username and password; the server answers with an HttpOnly cookie. */
import { ApiError, post } from "../api/client";
import { h } from "../dom";
import { notice } from "../ui/layout";

export function loginPage(root: HTMLElement, onSignedIn: () => void): void {
  const username = h("input", { name: "username", autocomplete: "username", required: true, autofocus: true });
  const password = h("input", { name: "password", type: "password", autocomplete: "current-password", required: true });
  const message = h("div", { class: "message" });
  const submit = h("button", { type: "submit", class: "primary" }, "Sign in");
  const form = h(
    "form",
    { class: "login card", "aria-label": "Sign in" },
    h("h1", {}, "COWALK-Mobile 2"),
    h("p", { class: "muted" }, "Clinician dashboard"),
    h("label", {}, "Username", username),
    h("label", {}, "Password", password),
    submit,
    message,
  );
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    submit.disabled = true;
    message.replaceChildren();
    try {
      await post("/auth/login", { username: username.value.trim(), password: password.value });
      onSignedIn();
    } catch (error) {
      const text =
        error instanceof ApiError && error.status === 401 ? "Wrong username or password." : (error as Error).message;
      message.append(notice(text, "error"));
      password.value = "";
      password.focus();
    } finally {
      submit.disabled = false;
    }
  });
  root.replaceChildren(h("div", { class: "login-screen" }, form));
}
