/** What to say when there is no report to show, in plain words. */
import { ApiError } from "../../api/client";

/** `refreshing`: the page re-reads the report by itself (the session records), so no need to press Refresh. */
export function reportMessage(error: unknown, refreshing = false): string {
  if (error instanceof ApiError) {
    if (error.status === 409)
      return `The report appears once each leg has completed a stride. Let the patient walk a little longer${refreshing ? "; this page updates by itself." : ", then refresh."}`;
    if (error.status === 404) return "This session was never recorded, so there is no report. Start the session and let the patient walk to record one.";
    return `The report could not be loaded: ${error.message}`;
  }
  return `The report could not be loaded: ${(error as Error).message}`;
}
