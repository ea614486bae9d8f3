"""Transfer-learning probes on frozen features: scikit-learn regressors and a linear classifier."""

from __future__ import annotations

import numpy as np
from sklearn.linear_model import LogisticRegression, RidgeCV
from sklearn.neural_network import MLPRegressor
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

REGRESSORS = ("ridge", "mlp")


def make_regressor(kind: str, seed: int = 0, n_train: int = 1000):
    """Scaling + ridge (alpha by CV) or scaling + a one-hidden-layer MLP (early stopping when data allow)."""
    if kind == "ridge":
        return make_pipeline(StandardScaler(), RidgeCV(alphas=np.logspace(-2, 4, 13)))
    if kind == "mlp":
        return make_pipeline(StandardScaler(), MLPRegressor(hidden_layer_sizes=(256,), alpha=1e-3, max_iter=400,
                                                            early_stopping=n_train >= 100, random_state=seed))
    raise ValueError(f"unknown regressor '{kind}'")


def fit_predict(kind: str, X_train, y_train, X_test, seed: int = 0) -> np.ndarray:
    """Fit a regressor on train features and predict the test ones."""
    model = make_regressor(kind, seed, n_train=len(X_train))
    model.fit(X_train, y_train)
    return model.predict(X_test)


def angle_to_target(angle_deg: np.ndarray) -> np.ndarray:
    """Angles (deg, period 180) -> (sin 2a, cos 2a), so 0 and 180 are the same direction."""
    a = np.radians(np.asarray(angle_deg, dtype=np.float64)) * 2
    return np.stack([np.sin(a), np.cos(a)], axis=1)


def target_to_angle(sc: np.ndarray) -> np.ndarray:
    """(sin 2a, cos 2a) -> angle in [0, 180) degrees."""
    return np.degrees(np.arctan2(sc[:, 0], sc[:, 1]) / 2) % 180


def angle_error_deg(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Absolute angular difference with period 180 degrees, in [0, 90]."""
    d = np.abs(np.asarray(pred) - np.asarray(true)) % 180
    return np.minimum(d, 180 - d)


def linear_class_probe(X_train, c_train, X_test, c_test, seed: int = 0) -> dict:
    """Accuracy of a linear (logistic) probe of class from features, with chance = majority-class rate."""
    model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000, C=0.1, random_state=seed))
    model.fit(X_train, c_train)
    acc = float((model.predict(X_test) == np.asarray(c_test)).mean())
    values, counts = np.unique(np.asarray(c_train), return_counts=True)
    majority = values[np.argmax(counts)]
    chance = float((np.asarray(c_test) == majority).mean())
    return {"accuracy": acc, "chance": chance, "n_classes": int(len(values)), "n": int(len(c_test))}
