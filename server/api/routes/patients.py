"""Patients: therapists and admins create and change them; everyone logged in reads them."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query

from server.api.deps import ClockDep, CurrentUser, SessionDep, TherapistUser
from server.db.repositories import PatientRepository
from server.schemas.common import MAX_ID
from server.schemas.patients import PatientCreate, PatientPublic, PatientsPublic, PatientUpdate
from server.services import patients

router = APIRouter(prefix="/patients", tags=["patients"])

PatientId = Annotated[int, Path(ge=1, le=MAX_ID)]


@router.get("")
def list_patients(
    db: SessionDep,
    _user: CurrentUser,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
) -> PatientsPublic:
    """All patients, oldest first."""
    rows, count = PatientRepository(db).page(offset=offset, limit=limit)
    return PatientsPublic(data=[PatientPublic.model_validate(row) for row in rows], count=count)


@router.post("", status_code=201)
def create_patient(
    body: PatientCreate, db: SessionDep, clock: ClockDep, user: TherapistUser
) -> PatientPublic:
    """Creates a patient with a pseudonymous code; the prescription must lie inside the hard bounds."""
    return PatientPublic.model_validate(patients.create_patient(db, clock, user, body))


@router.get("/{patient_id}")
def read_patient(patient_id: PatientId, db: SessionDep, _user: CurrentUser) -> PatientPublic:
    """One patient."""
    return PatientPublic.model_validate(patients.get_patient(db, patient_id))


@router.patch("/{patient_id}")
def update_patient(
    patient_id: PatientId, body: PatientUpdate, db: SessionDep, clock: ClockDep, user: TherapistUser
) -> PatientPublic:
    """Changes a patient; the resulting prescription is checked as a whole."""
    return PatientPublic.model_validate(patients.update_patient(db, clock, user, patient_id, body))
